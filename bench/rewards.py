"""The discriminator's rewards over training, per run: at every --every env steps, the
training-episode length, the mean reward of the absorbing state and of the ordinary states, and
the discriminator's accuracy, from each run's train.csv, as one CSV on stdout. Where the absorbing
state's reward is above the ordinary states', ending an episode pays more than living on (C32).
A row logged before the first update (HalfCheetah's at 10k env steps) has no rewards or
accuracy; they stay empty.

  python bench/rewards.py /work/sweeps/regularizers_hopper/runs/* > rewards.csv
"""
import csv
import os
import sys

from absl import app
from absl import flags

flags.DEFINE_integer('every', 20000, 'Env steps between rows.')
FLAGS = flags.FLAGS
COLUMNS = ('mean_episode_length', 'reward_absorbing', 'reward_ordinary', 'disc_accuracy')


def main(argv):
  if len(argv) < 2:
    raise app.UsageError('Name one or more run directories.')
  out = csv.writer(sys.stdout)
  out.writerow(['run', 'step', *COLUMNS])  # run: the directory as named.
  for run in argv[1:]:
    with open(os.path.join(run, 'train.csv')) as f:
      for row in csv.DictReader(f):
        if int(row['step']) % FLAGS.every == 0:
          out.writerow([run.rstrip('/'), row['step'],
                        *(round(float(row[k]), 3) if row[k] else '' for k in COLUMNS)])


if __name__ == '__main__':
  app.run(main)

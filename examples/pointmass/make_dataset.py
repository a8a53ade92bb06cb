"""Records the scripted expert's episodes as the Minari dataset pointmass/expert-v0 (in minari's
dataset directory, $MINARI_DATASETS_PATH or ~/.minari/datasets), as a user of another library
would ship their data. Usage: python make_dataset.py [num_episodes]"""
import sys

import gymnasium as gym
import minari

import pointmass

DATASET_ID = 'pointmass/expert-v0'


def main(num_episodes=50):
  if DATASET_ID in minari.list_local_datasets():
    minari.delete_dataset(DATASET_ID)
  env = minari.DataCollector(gym.make('pointmass/PointMass-v0'))
  for episode in range(num_episodes):
    obs, _ = env.reset(seed=episode)
    done = False
    while not done:
      obs, _, terminated, truncated, _ = env.step(pointmass.expert(obs))
      done = terminated or truncated
  dataset = env.create_dataset(dataset_id=DATASET_ID, algorithm_name='scripted expert',
                               description='PointMass-v0: the scripted expert of pointmass.py')
  print(f'{DATASET_ID}: {dataset.total_episodes} episodes, {dataset.total_steps} steps')


if __name__ == '__main__':
  main(*map(int, sys.argv[1:]))

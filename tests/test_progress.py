"""A run's progress display (ailgin.run.progress): a bar naming its phase on a terminal, plain
lines in a log, nothing when disabled; and what a run shows phase by phase."""
import io

import ailgin
from ailgin.run import progress
from test_train import FILES, TINY


class Terminal(io.StringIO):
  def isatty(self):
    return True


def test_plain_lines_name_the_phase_at_its_start_and_then_every_so_often(monkeypatch):
  out = io.StringIO()
  display = progress.Progress(True, 'Hopper-v5', out)
  display.start('BC pretraining', 10000, unit='steps')
  display.advance(1000)  # Within PLAIN_EVERY of the phase's line: nothing.
  display.start('filling the replay', 100000)
  display.rename('training')
  display.rename('training')  # The same phase: nothing.
  monkeypatch.setattr(progress, 'PLAIN_EVERY', 0.0)
  display.advance(25000, note='last eval 3.0')
  display.close()
  assert out.getvalue().splitlines() == [
      '[Hopper-v5] BC pretraining: 0/10000 steps (0%)',
      '[Hopper-v5] filling the replay: 0/100000 env steps (0%)',
      '[Hopper-v5] training: 0/100000 env steps (0%)',
      '[Hopper-v5] training: 25000/100000 env steps (25%) | last eval 3.0']


def test_a_terminal_gets_a_bar_with_its_phase_rate_and_eta():
  out = Terminal()
  display = progress.Progress(True, 'Hopper-v5', out)
  display.start('training', 1000, done=200)  # A resumed run starts where it stopped.
  for step in range(201, 1001):
    display.advance(step, note='last eval 3.0' if step == 600 else '')
  display.rename('evaluation')
  display.close()
  text = out.getvalue()
  assert '[Hopper-v5] training' in text and '[Hopper-v5] evaluation' in text
  assert '1000/1000' in text and 'env steps/s' in text and '<' in text  # Elapsed<remaining.
  assert 'last eval 3.0' in text


def test_a_disabled_display_shows_nothing():
  out = Terminal()
  display = progress.Progress(False, 'Hopper-v5', out)
  display.start('training', 10)
  display.advance(5, note='x')
  display.rename('evaluation')
  display.close()
  assert out.getvalue() == ''


def test_a_run_shows_each_of_its_phases(tmp_path, capsys):
  """With progress on and stderr a log (no terminal): BC pretraining, filling the replay,
  training and evaluation each get a line; the run's result is the one without progress."""
  shown = ailgin.train(FILES, TINY, workdir=str(tmp_path / 'shown'), progress=True)
  lines = capsys.readouterr().err.splitlines()
  for phase in ('BC pretraining: 0/10 steps', 'filling the replay: 0/600 env steps',
                'training: ', 'evaluation: 600/600 env steps'):
    assert any(line.startswith(f'[InvertedPendulum-v5] {phase}') for line in lines), phase
  quiet = ailgin.train(FILES, TINY, workdir=str(tmp_path / 'quiet'))
  assert shown == quiet

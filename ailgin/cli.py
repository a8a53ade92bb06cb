"""What the command-line entry points share: the gin flags and quiet logs."""
import logging

from absl import flags
from absl import logging as absl_logging

GIN_FILES = flags.DEFINE_multi_string(
    'gin_files', [], 'Gin files to compose, in order (a path, or relative to gin/ or launch/).')
GIN_BINDINGS = flags.DEFINE_multi_string(
    'gin_bindings', [], 'Gin bindings applied after the files, e.g. "regularizer=\'gp\'" or '
    '"SAC.learning_rate=1e-3"; repeatable.')


class _DropSearchNoise(logging.Filter):
  """Hides gin's per-candidate 'Path not found' lines and JAX's missing-TPU notice."""

  def filter(self, record):
    return not (record.pathname.endswith('resource_reader.py')
                or 'Unable to initialize backend' in str(record.msg))


def quiet_logs():
  """Called by the entry points: keeps their output to what a user needs."""
  absl_logging.get_absl_handler().addFilter(_DropSearchNoise())

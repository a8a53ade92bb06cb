"""The gin flags shared by the command-line entry points."""
from absl import flags

GIN_FILES = flags.DEFINE_multi_string(
    'gin_files', [], 'Gin files to compose, in order (a path, or relative to gin/ or launch/).')
GIN_BINDINGS = flags.DEFINE_multi_string(
    'gin_bindings', [], 'Gin bindings applied after the files, e.g. "regularizer=\'gp\'" or '
    '"SAC.learning_rate=1e-3"; repeatable.')

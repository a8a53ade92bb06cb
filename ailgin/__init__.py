"""ailgin: the generic adversarial imitation learning agent of Orsini et al. (NeurIPS 2021).

The Python API (ailgin.api) is ``ailgin.train``, ``ailgin.load_run``, ``ailgin.rollout``,
``ailgin.record`` (a video), ``ailgin.read_results``, ``ailgin.percentiles`` and
``ailgin.analyze`` (all of ailgin-analyze); it is
imported on first use, so that the commands that need no JAX (``ailgin-choices``) start without
it.
"""
import logging

__version__ = '0.1.0'

# With MUJOCO_GL=egl or osmesa (a headless server's setting, and what ailgin.video sets where
# there is no display), MuJoCo imports PyOpenGL, which logs "No OpenGL_accelerate module
# loaded" at INFO: through absl's handler that is a stray line on stderr. Unless you set it.
if logging.getLogger('OpenGL').level == logging.NOTSET:
  logging.getLogger('OpenGL').setLevel(logging.WARNING)

API = ('train', 'load_run', 'Run', 'rollout', 'record', 'read_results', 'percentiles',
       'analyze')


def __getattr__(name):
  if name in API:
    from ailgin import api  # pylint: disable=import-outside-toplevel
    return getattr(api, name)
  raise AttributeError(f'module {__name__!r} has no attribute {name!r}')

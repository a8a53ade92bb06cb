"""Packaging beside setup.cfg: a wheel ships the top-level gin/ and launch/ inside the package.

The design card keeps the gin fragments and launch files at the repository's top level; an
installed ailgin finds them as ``ailgin/configs/gin`` and ``ailgin/configs/launch``
(ailgin.config.CONFIG_ROOT, through importlib.resources), which this build step copies there.
An editable install reads the checkout's own directories instead.
"""
import os

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = os.path.dirname(os.path.abspath(__file__))


class BuildWithConfigs(build_py):
  """build_py, then gin/ and launch/ copied into the built package as ailgin/configs/."""

  def run(self):
    super().run()
    if getattr(self, 'editable_mode', False):
      return
    for name in ('gin', 'launch'):
      self.copy_tree(os.path.join(HERE, name),
                     os.path.join(self.build_lib, 'ailgin', 'configs', name))


setup(cmdclass={'build_py': BuildWithConfigs})

"""Every command's module imports into one process: their absl flags do not collide."""
import configparser
import importlib
import os

from ailgin import config


def test_every_console_script_imports_together():
  cfg = configparser.ConfigParser()
  cfg.read(os.path.join(config.REPO_ROOT, 'setup.cfg'))
  scripts = [line.split('=')[1].strip() for line in
             cfg['options.entry_points']['console_scripts'].strip().splitlines()]
  assert len(scripts) >= 6
  for target in scripts:
    module, func = target.split(':')
    assert callable(getattr(importlib.import_module(module), func))

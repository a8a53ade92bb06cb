"""Every command's module imports into one process: their absl flags do not collide."""
import configparser
import importlib
import os
import subprocess
import sys

import pytest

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


BAD_INPUTS = [
    ('ailgin.commands.train', ['--gin_files=launch/quickstart.gin', '--workdir={tmp}/run',
                      "--gin_bindings=demonstrations='/nope.h5'"],
     "ailgin-train: demonstration error: Demonstration file '/nope.h5' does not exist"),
    ('ailgin.commands.demos', ['--expert=/nope', '--out={tmp}/x.h5'],
     "ailgin-demos: No expert policy '/nope.npz'"),
    ('ailgin.commands.demos', ['--expert_workdir=/nope', '--out={tmp}/x.h5'],
     "ailgin-demos: '/nope' is not a run directory (no config.gin)"),
    ('ailgin.commands.demos', ['--task=Hoper-v5', '--score_key=x'],
     "ailgin-demos: Unknown task 'Hoper-v5'. Did you mean 'Hopper-v5'?"),
    ('ailgin.commands.choices', ['--filter=C99'], 'ailgin-choices: no choice matches'),
]


@pytest.mark.parametrize('module,args,message', BAD_INPUTS)
def test_bad_input_is_one_line_without_a_traceback(tmp_path, module, args, message):
  out = subprocess.run([sys.executable, '-m', module] + [a.format(tmp=tmp_path) for a in args],
                       cwd=config.REPO_ROOT, capture_output=True, text=True)
  assert out.returncode != 0 and 'Traceback' not in out.stderr, out.stderr
  assert out.stderr.strip().splitlines()[-1].startswith(message), out.stderr

import atexit
import os
import shutil
import tempfile

import gin
import pytest

from ailgin import config
from ailgin.study import processes

# Sweeps run by the tests claim cores among themselves only, not from the sweeps that may be
# running on the machine (which would keep them waiting for a free core); their subprocesses too.
processes.CORE_LOCK_DIR = tempfile.mkdtemp(prefix='ailgin-cores-')
os.environ['AILGIN_CORE_LOCK_DIR'] = processes.CORE_LOCK_DIR
atexit.register(shutil.rmtree, processes.CORE_LOCK_DIR, ignore_errors=True)
# Rows the tests' runs score (unscored tasks) go to a table of their own, never the user's.
_SCORES_DIR = tempfile.mkdtemp(prefix='ailgin-scores-')
os.environ['AILGIN_SCORES'] = os.path.join(_SCORES_DIR, 'scores.json')
atexit.register(shutil.rmtree, _SCORES_DIR, ignore_errors=True)


@pytest.fixture(autouse=True)
def clean_gin():
  """gin state is global: every test starts and ends with an empty config."""
  config.import_configurables()
  gin.clear_config()
  yield
  gin.clear_config()

import gin
import pytest

from ailgin import config


@pytest.fixture(autouse=True)
def clean_gin():
  """gin state is global: every test starts and ends with an empty config."""
  config.import_configurables()
  gin.clear_config()
  yield
  gin.clear_config()

"""Weights & Biases tracking (ailgin.run.tracking), in W&B's offline mode: what the W&B run
holds, read back from its .wandb file, is what the run's own files hold."""
import glob
import json
import struct

import pytest

import ailgin
from ailgin.run import metrics, runio
from test_train import FILES, TINY

wandb_pb = pytest.importorskip('wandb.proto.wandb_internal_pb2')


def _records(path):
  """The records of a .wandb file (W&B's log: a 7-byte header, then 32 KiB blocks of records,
  each a 7-byte header of checksum, length and kind (1 full, 2 first, 3 middle, 4 last))."""
  with open(path, 'rb') as f:
    data = f.read()
  assert data[:4] == b':W&B'
  pos, parts = 7, b''
  while pos + 7 <= len(data):
    if 32768 - pos % 32768 < 7:
      pos += 32768 - pos % 32768
      continue
    _, length, kind = struct.unpack('<IHB', data[pos:pos + 7])
    chunk, pos = data[pos + 7:pos + 7 + length], pos + 7 + length
    if kind == 0:
      continue
    parts = chunk if kind in (1, 2) else parts + chunk
    if kind in (1, 4):
      record = wandb_pb.Record()
      record.ParseFromString(parts)
      yield record


def _items(items):
  return {i.key or '/'.join(i.nested_key): json.loads(i.value_json) for i in items}


def test_a_run_logged_to_wandb_offline_holds_its_rows_config_and_result(tmp_path, monkeypatch):
  monkeypatch.setenv('WANDB_SILENT', 'true')
  workdir = tmp_path / 'run'
  result = ailgin.train(FILES, TINY, workdir=str(workdir),
                        wandb={'project': 'ailgin-tests', 'mode': 'offline'})
  run_id = json.loads((workdir / 'wandb.json').read_text())['id']
  files = glob.glob(str(workdir / 'wandb' / 'offline-run-*' / f'run-{run_id}.wandb'))
  assert len(files) == 1
  records = list(_records(files[0]))
  history = [_items(r.history.item) for r in records if r.WhichOneof('record_type') == 'history']
  writer = metrics.MetricsWriter(str(workdir))
  rows = [(name, row) for name in ('train', 'eval') for row in writer.read(name)]
  assert len(history) == len(rows) > 2
  for name, row in rows:  # Each row once, its numbers under TensorBoard's names, at env_step.
    sent = [h for h in history if h['env_step'] == row['step'] and f'{name}/step' not in h
            and any(k.startswith(name + '/') for k in h)]
    assert len(sent) == 1, (name, row['step'])
    for k, v in row.items():
      if k != 'step' and isinstance(v, (int, float)) and not isinstance(v, bool):
        assert sent[0][f'{name}/{k}'] == pytest.approx(v), k
  run = next(r.run for r in records if r.WhichOneof('record_type') == 'run')
  assert run.run_id == run_id and run.project == 'ailgin-tests' and run.display_name == 'run'
  config = _items(run.config.update)
  choices = json.loads((workdir / 'choices.json').read_text())
  assert runio.jsonable(config['choices']) == {c: r['value'] for c, r in choices.items()}
  assert config['task'] == 'InvertedPendulum-v5'
  assert config['gin_config'] == (workdir / 'config.gin').read_text()
  updates = [_items(r.config.update) for r in records if r.WhichOneof('record_type') == 'config']
  assert any(u.get('operative_gin_config') == (workdir / 'operative_config.gin').read_text()
             for u in updates)
  summary: dict = {}
  for r in records:
    if r.WhichOneof('record_type') == 'summary':
      summary.update(_items(r.summary.update))
  assert summary['normalized_final'] == pytest.approx(result['normalized_final'])
  assert [r.exit.exit_code for r in records if r.WhichOneof('record_type') == 'exit'] == [0]

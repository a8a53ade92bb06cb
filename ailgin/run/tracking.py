"""Experiment tracking beside the run's own files: a Weights & Biases run (the ``wandb`` extra).

A run's rows go to W&B under the names TensorBoard has (``train/<key>``, ``eval/<key>``, the keys
of train.jsonl and eval.jsonl), against ``env_step``; its config is the run's choices and gin
config, its operative gin config added and its result in the summary when it finishes. The W&B
run's id is kept in the run directory (wandb.json), so that a resumed run continues the same W&B
run; W&B keeps what it was sent, so the rows a killed run logged after its last checkpoint
appear there twice (its train.jsonl holds them once).
"""
import json
import os
import secrets
from typing import Optional

from ailgin import config, registry
from ailgin.run import runio

ID_FILE = 'wandb.json'


class WandbTracker:
  """One W&B run of the run in ``workdir`` (``mode``: W&B's 'online', 'offline' or 'disabled';
  None: its own default, WANDB_MODE)."""

  def __init__(self, workdir: str, project: str, choices: dict, entity: Optional[str] = None,
               group: Optional[str] = None, mode: Optional[str] = None):
    try:
      import wandb  # pylint: disable=import-outside-toplevel
    except ImportError as e:
      raise config.ConfigError('--wandb_project needs Weights & Biases: pip install '
                               '"ailgin[wandb]".') from e
    import gin  # pylint: disable=import-outside-toplevel
    path = os.path.join(workdir, ID_FILE)
    if os.path.exists(path):
      with open(path) as f:
        run_id = json.load(f)['id']
    else:
      run_id = secrets.token_hex(6)  # W&B ids are letters and digits.
      runio.write_json(path, {'id': run_id, 'project': project})
    self.run = wandb.init(
        project=project, entity=entity, group=group, mode=mode,  # type: ignore[arg-type]
        dir=workdir, id=run_id,
        resume='allow', name=os.path.basename(os.path.abspath(workdir)),
        config={'choices': {c: r['value'] for c, r in registry.record(choices).items()},
                'task': config.query('%task'), 'gin_config': gin.config_str()})
    self.run.define_metric('env_step')
    for name in ('train', 'eval'):
      self.run.define_metric(f'{name}/*', step_metric='env_step')

  def log(self, name: str, row: dict) -> None:
    """One row of ``name`` ('train' or 'eval'): its numbers, as TensorBoard gets them."""
    values = {f'{name}/{k}': v for k, v in row.items()
              if k != 'step' and isinstance(v, (int, float)) and not isinstance(v, bool)}
    self.run.log({'env_step': row['step'], **values})

  def finish(self, result: Optional[dict] = None, operative_config: Optional[str] = None) -> None:
    """Ends the W&B run: with the run's result and operative config where it finished, marked
    failed where it did not."""
    if operative_config is not None:
      self.run.config.update({'operative_gin_config': operative_config}, allow_val_change=True)
    if result is not None:
      self.run.summary.update({k: v for k, v in result.items() if not isinstance(v, list)})
    self.run.finish(exit_code=0 if result is not None else 1)


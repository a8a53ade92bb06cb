"""The columns of a sweep's results table: what ``ailgin-sweep --export`` writes
(ailgin.study.exports) and ``ailgin-analyze`` reads (ailgin.study.analysis), defined once.

A row per run: ID_COLUMNS, then one column per sampled choice (its value as text, empty where
inactive), then ``<name>_<i>`` for each of EVAL_COLUMNS and evaluation i, then SCORE_COLUMNS
(normalized: 0 = random policy, 1 = expert) and STATUS.
"""
import re

ID_COLUMNS = ('run_id', 'config_id', 'task', 'seed')
# The per-evaluation columns (<name>_<i>) and the result.json lists they come from: the raw
# return, the normalized one, the mean training-episode length before it, its env steps.
EVAL_COLUMNS = (('eval', 'evals'), ('norm_eval', 'normalized_evals'),
                ('ep_len', 'train_episode_lengths'), ('step', 'eval_steps'))
SCORE_COLUMNS = ('avg', 'final')  # result.json's normalized_avg, normalized_final.
# The same two of the raw returns (eval_*), for runs of a task without an expert score; figures
# averaged over several tasks then mix their scales.
RAW_SCORES = ('raw_avg', 'raw_final')
SCORES = SCORE_COLUMNS + RAW_SCORES  # What ailgin-analyze --score may read.
FAILED = ('exclude', 'zero')  # What ailgin-analyze does with runs not done (--failed).
STATUS = 'status'
_EVAL_COLUMN = re.compile(rf'({"|".join(name for name, _ in EVAL_COLUMNS)})_\d+')


def is_eval_column(name: str) -> bool:
  """A per-evaluation column: eval_3, norm_eval_3, ep_len_3, step_3 (not C29's
  eval_behavior_policy_type, a choice)."""
  return _EVAL_COLUMN.fullmatch(name) is not None

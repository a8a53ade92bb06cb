"""Learning check: AIL with the paper's best choices (sized down) imitates the quickstart expert."""
from ailgin.commands import train


def test_quickstart_ail_reaches_expert_level(tmp_path):
  scores = train.run(str(tmp_path), 0, ['launch/quickstart.gin'],
                     ['num_env_steps = 18000', 'num_evaluations = 3'], progress=False)
  assert scores['normalized_final'] >= 0.9, scores

"""The discriminator and what turns it into rewards: its network (C35-C41), training loss and
regularizers (C42, C45-C54) and the reward functions (C30, C31).

``REGULARIZERS`` is the regularizer table the registry reads without importing JAX: C45's
options and C42's default learning rate under each (App. D) come from its rows, and
``ailgin.discriminator.regularizers.get`` builds a row's loss and optimizer. A new regularizer is
its loss function in ``regularizers.py`` (where it needs one) and its row here
(tests/test_config.py checks that nothing else needs an edit).
"""
import dataclasses
from typing import Dict


@dataclasses.dataclass(frozen=True)
class Regularizer:
  """One C45 value: C42's default learning rate under it and what it changes in training."""
  learning_rate: float  # C42's default with this regularizer (App. D).
  loss: str = 'cross_entropy_loss'  # A loss function of ailgin.discriminator.regularizers.
  optimizer: str = 'adam'  # An optimizer factory there: (learning rate, config) -> optax.
  spectral_norm: bool = False  # Spectral normalization of every layer.
  dropout: bool = False  # C51, C52 rates apply.


# C45 value -> regularizer.
REGULARIZERS: Dict[str, Regularizer] = {
    'none': Regularizer(1e-6),
    'gp': Regularizer(3e-5, loss='gradient_penalty_loss'),
    'spectral_norm': Regularizer(3e-5, spectral_norm=True),
    'mixup': Regularizer(3e-5, loss='mixup_loss'),
    'pugail': Regularizer(1e-6, loss='pugail_loss'),
    'dropout': Regularizer(3e-5, dropout=True),
    'weight_decay': Regularizer(3e-5, optimizer='adamw'),
    'entropy': Regularizer(1e-6, loss='entropy_loss'),
}

"""ailgin: the generic adversarial imitation learning agent of Orsini et al. (NeurIPS 2021)."""
__version__ = '0.1.0'

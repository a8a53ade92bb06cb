"""The paper's 56 investigated choices (App. C), in C-number order: the single source of truth.

Each row names the gin parameter(s) that consume the choice, its type, default (the paper's
best value, App. D), the condition under which it applies and the value sets of the paper's
three sweeps (App. F-H). A value set is a list, or a dict ``parent value -> list`` where the
appendix samples the choice separately under each value of its parent (the condition's
choice). Gin defaults, listings and sweeps all derive from this table; what the parts say of
themselves it reads from them: C8's options and which learners C27, C28, C33, C40 and C56 apply
to from the learner catalog (ailgin.rl.LEARNERS), C45's options and C42's default under each
regularizer from the regularizer table (ailgin.discriminator.REGULARIZERS), the C-numbers'
range from the rows.
"""
import dataclasses
from typing import Any, Optional

from ailgin import rl
from ailgin.discriminator import REGULARIZERS

INF = float('inf')
EXPERIMENTS = ('wide', 'main', 'tradeoffs')
OFF_POLICY = tuple(name for name, learner in rl.LEARNERS.items() if not learner.on_policy)
STOCHASTIC = tuple(name for name, learner in rl.LEARNERS.items() if learner.stochastic)


@dataclasses.dataclass(frozen=True)
class Choice:
  cnum: int
  name: str
  gin: tuple  # Gin parameters ("Configurable.param") that receive the value.
  type: type
  default: Any
  description: str
  options: Optional[tuple] = None  # The allowed values of a categorical choice.
  condition: Optional[tuple] = None  # (parent choice name, parent values where it applies).
  values: dict = dataclasses.field(default_factory=dict)  # experiment -> list | {parent: list}.
  note: str = ''  # How a default of None is resolved, where default_by does not say.
  # A default that depends on another choice: (that choice, {its value: this default}).
  default_by: Optional[tuple] = None
  allows_inf: bool = False
  values_parent: Optional[str] = None  # Keys of per-parent value sets (default: the condition's).

  @property
  def default_note(self) -> str:
    """How a default of None is resolved (the listing's default column)."""
    if self.default_by is None:
      return self.note
    parent, table = self.default_by
    by_value: dict = {}
    for value, default in table.items():
      by_value.setdefault(default, []).append(value)
    either = lambda vals: ', '.join(vals[:-1]) + ' or ' * (len(vals) > 1) + vals[-1]
    rule = '; '.join(f'{d!r} with {parent} {either(vals)}' for d, vals in by_value.items())
    return f'{self.note}: {rule}' if self.note else rule

  def conditional_default(self, values: dict) -> Any:
    """This choice's default given the other choices' ``values`` (None without default_by)."""
    if self.default_by is None:
      return None
    parent, table = self.default_by
    return table[values[parent]]

  @property
  def parent(self) -> Optional[str]:
    """The choice whose value selects this one's per-parent value set, if any."""
    if self.values_parent:
      return self.values_parent
    return self.condition[0] if self.condition else None

  def sweep_values(self, experiment: str) -> Any:
    """The union of the experiment's value sets, or None where it does not sweep the choice."""
    spec = self.values.get(experiment)
    if spec is None:
      return None
    if isinstance(spec, dict):
      union = []
      for vals in spec.values():
        union += [v for v in vals if v not in union]
      if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in union):
        union.sort()
      return union
    return list(spec)

  @property
  def swept_range(self) -> Optional[tuple]:
    """(smallest, largest) value the paper's sweeps give this numeric choice; None where they
    sweep it nowhere or it is not a number."""
    numbers = [v for experiment in EXPERIMENTS for v in (self.sweep_values(experiment) or ())
               if isinstance(v, (int, float)) and not isinstance(v, bool)]
    return (min(numbers), max(numbers)) if numbers else None

  def condition_str(self) -> str:
    if self.condition is None:
      return 'always'
    parent, vals = self.condition
    if len(vals) == 1:
      return f'{parent} == {vals[0]!r}'
    return f"{parent} in ({', '.join(repr(v) for v in vals)})"


def _same(values):
  """The same value set in all three experiments."""
  return {e: values for e in EXPERIMENTS}


def _per(parents, values):
  return {p: values for p in parents}


def _cond(parent, *values):
  return (parent, tuple(values))


_ALGO = 'direct_rl_algorithm'
_REG = 'regularizer'
_SIGMA = [0.1, 0.2, 0.3, 0.5]
_SAC_LR = [0.0001, 0.0003, 0.001]
_SAC_ENT = [-2.0, -1.0, -0.5, 0.0]
_SAC_TAU = [0.001, 0.003, 0.01, 0.03]
_REPLAY = [300000, 1000000, 3000000]
_REGS = ['gp', 'mixup', 'none', 'pugail', 'dropout', 'entropy', 'spectral_norm', 'weight_decay']
_NOT_BEST = ' (not in the paper\'s best-value table; a common default)'

CHOICES = (
    Choice(1, 'num_policy_layers', ('NetworkSpec.num_policy_layers',), int, 2,
           'Number of hidden layers of the policy MLP.',
           values=dict(wide=[1, 2, 3], main=[1, 2, 3], tradeoffs=[1, 2, 3])),
    Choice(2, 'policy_layer_size', ('NetworkSpec.policy_layer_size',), int, 256,
           'Width of the policy hidden layers.', values=_same([64, 128, 256, 512])),
    Choice(3, 'num_critic_layers', ('NetworkSpec.num_critic_layers',), int, 2,
           'Number of hidden layers of the critic / value MLP.',
           values=dict(wide=[1, 2, 3], main=[2, 3], tradeoffs=[2, 3])),
    Choice(4, 'critic_layer_size', ('NetworkSpec.critic_layer_size',), int, 256,
           'Width of the critic hidden layers.',
           values=dict(wide=[64, 128, 256, 512], main=[256, 512], tradeoffs=[256, 512])),
    Choice(5, 'activation', ('NetworkSpec.activation',), str, 'relu',
           'Activation of the policy and critic networks.', options=('relu', 'tanh'),
           values=_same(['relu', 'tanh'])),
    Choice(6, 'discount', ('RunConfig.discount',), float, 0.97,
           'RL discount factor (also the gamma of AIRL shaping).',
           values=dict(wide=[0.9, 0.97, 0.99, 0.997], main=[0.97, 0.99], tradeoffs=[0.97, 0.99])),
    Choice(7, 'batch_size', ('ReplayConfig.batch_size',), int, 256,
           'Minibatch size (for PPO: experience fragments per policy update).',
           values=dict(wide={'sac': [256], 'd4pg': [256], 'td3': [256], 'ppo': [64, 128, 256]},
                       main=[256], tradeoffs=[64, 128, 256, 512, 1024]),
           values_parent='direct_rl_algorithm'),
    Choice(8, 'direct_rl_algorithm', ('RunConfig.direct_rl_algorithm',), str, 'sac',
           'RL algorithm training the policy.', options=tuple(rl.LEARNERS),
           values=dict(wide=['d4pg', 'ppo', 'sac', 'td3'], main=['d4pg', 'sac', 'td3'],
                       tradeoffs=['d4pg', 'sac', 'td3'])),
    Choice(9, 'ppo_unroll_length', ('PPO.unroll_length',), int, 16,
           'Transitions per PPO experience fragment' + _NOT_BEST + '.',
           condition=_cond(_ALGO, 'ppo'), values=dict(wide=[4, 8, 16, 32])),
    Choice(10, 'ppo_num_epochs', ('PPO.num_epochs',), int, 5,
           'Passes over the gathered data per PPO update' + _NOT_BEST + '.',
           condition=_cond(_ALGO, 'ppo'), values=dict(wide=[2, 5, 10, 20])),
    Choice(11, 'ppo_num_minibatches', ('PPO.num_minibatches',), int, 32,
           'Minibatches per PPO pass' + _NOT_BEST + '.',
           condition=_cond(_ALGO, 'ppo'), values=dict(wide=[8, 16, 32, 64])),
    Choice(12, 'ppo_clipping_epsilon', ('PPO.clipping_epsilon',), float, 0.2,
           'PPO clipping threshold' + _NOT_BEST + '.',
           condition=_cond(_ALGO, 'ppo'), values=dict(wide=[0.1, 0.2, 0.3])),
    Choice(13, 'ppo_entropy_cost', ('PPO.entropy_cost',), float, 0.001,
           'PPO entropy loss coefficient' + _NOT_BEST + '.',
           condition=_cond(_ALGO, 'ppo'), values=dict(wide=[0.0, 0.001, 0.003, 0.01, 0.03, 0.1])),
    Choice(14, 'ppo_learning_rate', ('PPO.learning_rate',), float, 0.0003,
           'PPO Adam learning rate' + _NOT_BEST + '.',
           condition=_cond(_ALGO, 'ppo'), values=dict(wide=[3e-05, 0.0001, 0.0003])),
    Choice(15, 'ppo_gae_lambda', ('PPO.gae_lambda',), float, 0.95,
           'GAE mixing coefficient lambda' + _NOT_BEST + '.',
           condition=_cond(_ALGO, 'ppo'), values=dict(wide=[0.8, 0.9, 0.95, 0.99])),
    Choice(16, 'sac_target_entropy_per_dimension', ('SAC.target_entropy_per_dimension',), float,
           -0.5, 'SAC entropy constraint: at least action_dims times this value.',
           condition=_cond(_ALGO, 'sac'), values=_same(_SAC_ENT)),
    Choice(17, 'sac_learning_rate', ('SAC.learning_rate',), float, 0.0003,
           'SAC Adam learning rate (policy, critics, temperature).',
           condition=_cond(_ALGO, 'sac'), values=_same(_SAC_LR)),
    Choice(18, 'sac_tau', ('SAC.tau',), float, 0.01,
           'Polyak coefficient of the SAC target critics, updated after each minibatch.',
           condition=_cond(_ALGO, 'sac'), values=_same(_SAC_TAU)),
    Choice(19, 'td3_policy_learning_rate', ('TD3.policy_learning_rate',), float, 0.0003,
           'TD3 actor learning rate' + _NOT_BEST + '.',
           condition=_cond(_ALGO, 'td3'), values=_same([0.0001, 0.0003, 0.001])),
    Choice(20, 'td3_critic_learning_rate', ('TD3.critic_learning_rate',), float, 0.0003,
           'TD3 critic learning rate' + _NOT_BEST + '.',
           condition=_cond(_ALGO, 'td3'), values=_same([0.0001, 0.0003, 0.001])),
    Choice(21, 'rl_sigma', ('TD3.sigma', 'D4PG.sigma'), float, 0.2,
           'Std of the Gaussian exploration noise of TD3 and D4PG' + _NOT_BEST + '.',
           condition=_cond(_ALGO, 'td3', 'd4pg'), values=_same(_per(('d4pg', 'td3'), _SIGMA))),
    Choice(22, 'td3_gradient_clipping', ('TD3.gradient_clipping',), float, INF,
           'Clip norm of the TD3 actor gradients (inf: no clipping)' + _NOT_BEST + '.',
           condition=_cond(_ALGO, 'td3'), values=_same([40.0, INF]), allows_inf=True),
    Choice(23, 'num_atoms', ('D4PG.num_atoms',), int, 101,
           'Atoms of the D4PG distributional critic' + _NOT_BEST + '.',
           condition=_cond(_ALGO, 'd4pg'), values=_same([51, 101, 201, 401])),
    Choice(24, 'vmax', ('D4PG.vmax',), float, 750.0,
           'D4PG atoms span [-vmax, vmax]' + _NOT_BEST + '.',
           condition=_cond(_ALGO, 'd4pg'), values=_same([150.0, 750.0, 1500.0])),
    Choice(25, 'n_step', ('D4PG.n_step',), int, 3,
           'D4PG n-step return length' + _NOT_BEST + '.',
           condition=_cond(_ALGO, 'd4pg'), values=_same([1, 3, 5])),
    Choice(26, 'd4pg_learning_rate', ('D4PG.learning_rate',), float, 0.0001,
           'D4PG learning rate' + _NOT_BEST + '.',
           condition=_cond(_ALGO, 'd4pg'), values=_same([3e-05, 0.0001, 0.0003])),
    Choice(27, 'samples_per_insert', ('ReplayConfig.samples_per_insert',), int, 256,
           'Average number of times each transition is replayed.',
           condition=_cond(_ALGO, *OFF_POLICY),
           values=dict(wide=[256], main=[256], tradeoffs=[64, 128, 256, 512, 1024])),
    Choice(28, 'max_replay_size', ('ReplayConfig.max_replay_size',), int, 3000000,
           'Size of the FIFO RL replay buffer.', condition=_cond(_ALGO, *OFF_POLICY),
           values=_same(_REPLAY)),
    Choice(29, 'eval_behavior_policy_type', ('RunConfig.eval_behavior_policy_type',), str, 'mode',
           'Evaluation policy: sample, mode, or mean of 5 samples.',
           options=('stochastic', 'mode', 'average'),
           values=_same(['average', 'mode', 'stochastic'])),
    Choice(30, 'gail_reward', ('make_reward_fn.kind',), str, 'airl',
           'Reward from the logit h: -ln(1-D), AIRL (h), ln D, FAIRL (-h e^h).',
           options=('neg_log_one_minus_d', 'airl', 'log_d', 'fairl'),
           values=dict(wide=['neg_log_one_minus_d', 'airl', 'fairl', 'log_d'],
                       main=['neg_log_one_minus_d', 'airl', 'log_d'],
                       tradeoffs=['neg_log_one_minus_d', 'airl', 'log_d'])),
    Choice(31, 'gail_max_reward_magnitude', ('make_reward_fn.max_magnitude',), float, INF,
           'Rewards are clipped to this magnitude (inf: no clipping).',
           values=dict(wide=[0.5, 1.0, 2.0, 5.0, 10.0, 50.0, INF]), allows_inf=True),
    Choice(32, 'explicit_absorbing_state', ('ImitationConfig.explicit_absorbing_state',), bool,
           True,
           'Absorbing-state processing of terminal transitions (DAC).',
           values=_same([False, True])),
    Choice(33, 'expert_replay', ('ImitationConfig.expert_replay',), float, INF,
           'Policy-to-expert ratio of each RL minibatch (inf: no expert replay).',
           condition=_cond(_ALGO, *OFF_POLICY), allows_inf=True),
    Choice(34, 'pretrain_with_bc', ('ImitationConfig.pretrain_with_bc',), bool, True,
           'Pretrain the policy with behavior cloning (MSE, Adam 1e-4, batch 256).',
           values=_same([False, True])),
    Choice(35, 'gail_input', ('Discriminator.input',), str, 'sa',
           'Discriminator input: s, (s, a), (s, s\') or (s, a, s\').',
           options=('s', 'sa', 'ss', 'sas'), values=_same(['s', 'sa', 'sas', 'ss'])),
    Choice(36, 'gail_mlp_num_layers', ('Discriminator.num_layers',), int, 1,
           'Hidden layers of the discriminator MLP.', values=_same([1, 2, 3])),
    Choice(37, 'gail_mlp_num_width', ('Discriminator.width',), int, 64,
           'Width of the discriminator hidden layers.', values=_same([16, 32, 64, 128, 256, 512])),
    Choice(38, 'gail_mlp_activation', ('Discriminator.activation',), str, 'relu',
           'Activation of the discriminator MLP.',
           options=('elu', 'leaky_relu', 'relu', 'sigmoid', 'swish', 'tanh'),
           values=_same(['elu', 'leaky_relu', 'relu', 'sigmoid', 'swish', 'tanh'])),
    Choice(39, 'gail_discriminator_module', ('Discriminator.airl_shaping',), bool, False,
           'AIRL shaping: f = g + discount * h(s\') - h(s).', values=_same([False, True])),
    Choice(40, 'subtract_logp', ('Discriminator.subtract_logp',), bool, False,
           'Shift the discriminator logit by -log pi(a|s) of the current policy.',
           condition=_cond(_ALGO, *STOCHASTIC),
           values=dict(wide=_per(('sac', 'ppo'), [False, True]))),
    Choice(41, 'gail_mlp_last_layer_init_scale', ('Discriminator.last_layer_init_scale',), float,
           1.0, 'Scale of the last discriminator layer\'s lecun_uniform init.',
           values=_same([0.001, 1.0])),
    Choice(42, 'gail_discriminator_learning_rate', ('Discriminator.learning_rate',), float, None,
           'Discriminator Adam learning rate.',
           values=_same([1e-06, 3e-06, 1e-05, 3e-05, 0.0001, 0.0003]),
           note='App. D',
           default_by=(_REG, {name: r.learning_rate for name, r in REGULARIZERS.items()})),
    Choice(43, 'gail_max_replay_size', ('ImitationConfig.gail_max_replay_size',), int, 3000000,
           'FIFO replay of policy transitions for the discriminator.', values=_same(_REPLAY)),
    Choice(44, 'discriminator_to_rl_updates_ratio',
           ('ImitationConfig.discriminator_to_rl_updates_ratio',),
           int, 1, 'Discriminator steps before each RL step.',
           values=dict(wide=[1], main=[1], tradeoffs=[1, 2])),
    Choice(45, 'regularizer', ('Discriminator.regularizer',), str, 'spectral_norm',
           'Discriminator regularizer.', options=tuple(REGULARIZERS), values=_same(_REGS)),
    Choice(46, 'gp_target', ('Discriminator.gp_target',), float, 0.0,
           'Gradient-penalty target norm k.', condition=_cond(_REG, 'gp'),
           values=_same([0.0, 1.0])),
    Choice(47, 'gp_coef', ('Discriminator.gp_coef',), float, 1.0,
           'Gradient-penalty coefficient lambda.', condition=_cond(_REG, 'gp'),
           values=_same([0.1, 1.0, 10.0])),
    Choice(48, 'mixup_alpha', ('Discriminator.mixup_alpha',), float, 1.0,
           'Mixup Beta(alpha, alpha) parameter.', condition=_cond(_REG, 'mixup'),
           values=_same([0.1, 0.4, 1.0])),
    Choice(49, 'pugail_positive_class_prior', ('Discriminator.pugail_positive_class_prior',), float,
           0.7, 'PUGAIL prior eta of expert-like samples in policy data.',
           condition=_cond(_REG, 'pugail'), values=_same([0.25, 0.5, 0.7])),
    Choice(50, 'pugail_beta', ('Discriminator.pugail_beta',), float, INF,
           'PUGAIL clip -beta of the negative risk (inf: no clip).',
           condition=_cond(_REG, 'pugail'), values=_same([0.0, 0.7, INF]), allows_inf=True),
    Choice(51, 'dropout_hidden_rate', ('Discriminator.dropout_hidden_rate',), float, 0.75,
           'Dropout rate of the discriminator hidden layers.', condition=_cond(_REG, 'dropout'),
           values=_same([0.25, 0.5, 0.75])),
    Choice(52, 'dropout_input_rate', ('Discriminator.dropout_input_rate',), float, 0.5,
           'Dropout rate of the discriminator inputs.', condition=_cond(_REG, 'dropout'),
           values=_same([0.0, 0.25, 0.5, 0.75])),
    Choice(53, 'reg_weight_decay', ('Discriminator.weight_decay',), float, 10.0,
           'AdamW weight decay of the discriminator.', condition=_cond(_REG, 'weight_decay'),
           values=_same([0.3, 1.0, 3.0, 10.0, 30.0])),
    Choice(54, 'reg_entropy_coef', ('Discriminator.entropy_coef',), float, 0.03,
           'Coefficient of the discriminator entropy bonus.', condition=_cond(_REG, 'entropy'),
           values=_same([0.0003, 0.001, 0.003, 0.01, 0.03, 0.1, 0.3])),
    Choice(55, 'obs_normalization', ('RunConfig.obs_normalization',), str, None,
           'Observation normalization: none, fixed (demonstrations) or online (agent data).',
           options=('none', 'fixed', 'online'),
           values=dict(wide=['fixed', 'none'], main=['fixed', 'none', 'online'],
                       tradeoffs=['fixed', 'none']),
           note='per task: the value its gin/env fragment binds (App. D: task dependent)'),
    Choice(56, 'grad_updates_per_batch', ('ReplayConfig.grad_updates_per_batch',), int, 8,
           'N batches sampled at once and applied as N updates every N env steps.',
           condition=_cond(_ALGO, *OFF_POLICY),
           values=dict(wide=[8], main=[8], tradeoffs=[1, 2, 4, 8, 16, 32, 64])),
)

BY_NAME = {c.name: c for c in CHOICES}
BY_CNUM = {c.cnum: c for c in CHOICES}
assert [c.cnum for c in CHOICES] == list(range(1, len(CHOICES) + 1)), 'C-numbers run 1, 2, ...'


def is_active(choice: Choice, values: dict) -> bool:
  """Whether ``choice`` applies given the other choices' ``values`` (its condition, and its
  parent's, hold)."""
  if choice.condition is None:
    return True
  parent, allowed = choice.condition
  parent_choice = BY_NAME[parent]
  return is_active(parent_choice, values) and values.get(parent) in allowed


def record(values: dict) -> dict:
  """The run record of every choice: C-number -> {name, value, active}."""
  return {f'C{c.cnum}': {'name': c.name, 'value': values[c.name],
                         'active': is_active(c, values)} for c in CHOICES}

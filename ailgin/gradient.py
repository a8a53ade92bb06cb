"""One gradient step, as every learner takes it (jaxrl2's updaters): the gradient of a loss,
the optimizer's update, the update applied."""
from typing import Any, Callable
import jax
import optax
from ailgin.types import Params


def step(loss_fn: Callable, params: Params, opt_state: Any, optimizer: optax.GradientTransformation,
         *args: Any, has_aux: bool = False) -> tuple:
  """A step of ``optimizer`` on ``loss_fn(params, *args)``: (new params, new optimizer state, and
  the loss's auxiliary output with ``has_aux``, else the loss)."""
  if has_aux:
    grads, out = jax.grad(loss_fn, has_aux=True)(params, *args)
  else:
    out, grads = jax.value_and_grad(loss_fn)(params, *args)
  updates, opt_state = optimizer.update(grads, opt_state, params)
  return optax.apply_updates(params, updates), opt_state, out

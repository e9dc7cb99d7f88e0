"""Imagined behaviours: roll the ensemble out over a batch of controller parameters.

For B candidates, the gait's actions (B, T, 18) come from
:func:`rfqd_jax.controller.target_trajectory` once; they are cut into K = T // n model
steps of n control steps (the last ``T % n`` are dropped, as in the replay buffer) and
fed with the state to the model. Each of the E members propagates ITS OWN trajectory,
deterministically with its mean prediction, from the same start state (46,) and the
start pose (0, 0, 0); the predicted pose increments (heading frame, see
:mod:`rfqd_jax.state`) are integrated with :func:`rfqd_jax.state.compose_pose`.

Disagreement (paper eq. 1): at every model step, the expected L2 distance between the
mean outputs of two distinct members, ``E_{i != j} ||mu_i - mu_j||``, where ``mu`` is the
49-dim prediction in NORMALISED target space (z-scores, so pose and state dimensions
weigh alike), averaged over the K steps. Members are fed their own states, so later
steps compare predictions along diverging trajectories.

The rollout is one ``lax.scan`` over K steps whose body is the ensemble forward as
batched einsums over (E, B, features).
"""

from __future__ import annotations

import itertools
from functools import partial

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from rfqd_jax import task
from rfqd_jax.config import ControllerConfig, ModelConfig
from rfqd_jax.controller import target_trajectory
from rfqd_jax.model.ensemble import GaussianEnsemble, Precision, ensemble_from_config
from rfqd_jax.model.model_state import ModelState
from rfqd_jax.state import ACTION_DIM, POSE_DIM, STATE_DIM, compose_pose
from rfqd_jax.types import Array, Params


@flax.struct.dataclass
class Prediction:
    """Imagined outcome of B behaviours by an E-member ensemble.

    Attributes:
        final_pose: (B, 3) start-frame final pose: members' mean x, y, circular mean yaw.
        member_final_pose: (B, E, 3) each member's start-frame final pose.
        descriptor: (B, 2) task descriptor of ``final_pose``.
        fitness: (B,) task fitness of ``final_pose``.
        disagreement: (B,) paper eq. 1, in normalised target space (module docstring).
        valid: (B,) every predicted state, pose and the disagreement are finite.
        member_position_var: (B, E) each member's predicted variance of its final position per
            axis (m^2), where asked for (``with_variance``); None otherwise.
    """

    final_pose: Array
    member_final_pose: Array
    descriptor: Array
    fitness: Array
    disagreement: Array
    valid: Array
    member_position_var: Array | None = None


def pairwise_disagreement(outputs: Array) -> Array:
    """Mean L2 distance (B,) over member pairs i != j of outputs (E, B, D)."""
    pairs = np.array(list(itertools.combinations(range(outputs.shape[0]), 2)), dtype=np.int32).reshape(-1, 2)
    if len(pairs) == 0:
        return jnp.zeros(outputs.shape[1], outputs.dtype)
    diff = outputs[pairs[:, 0]] - outputs[pairs[:, 1]]  # (P, B, D)
    return jnp.mean(jnp.sqrt(jnp.sum(diff**2, axis=-1)), axis=0)


def mean_pose(poses: Array) -> Array:
    """Mean pose (..., 3) of poses (..., E, 3): arithmetic mean of x, y, circular mean of yaw."""
    yaw = jnp.arctan2(jnp.mean(jnp.sin(poses[..., 2]), -1), jnp.mean(jnp.cos(poses[..., 2]), -1))
    return jnp.concatenate([jnp.mean(poses[..., :2], axis=-2), yaw[..., None]], axis=-1)


@partial(
    jax.jit,
    static_argnames=("config", "controller_config", "ctrl_dt", "num_control_steps", "precision", "with_variance"),
)
def imagine(
    model_state: ModelState,
    params: Params,
    start_state: Array,
    config: ModelConfig,
    controller_config: ControllerConfig,
    ctrl_dt: float,
    num_control_steps: int,
    precision: Precision = None,
    with_variance: bool = False,
) -> Prediction:
    """Predict the outcome of B gaits from one start state.

    Args:
        model_state: trained model and its normalisers.
        params: (B, 36) controller parameters.
        start_state: (46,) model state at the gait start (layout in :mod:`rfqd_jax.state`).
        config: the model's config (members, hidden sizes, model step n).
        controller_config: the controller that turns params into actions.
        ctrl_dt: control period (s).
        num_control_steps: T, control steps of the gait; K = T // n model steps are run.
        precision: matmul precision of the ensemble (None: jax default).
        with_variance: also sum each member's predicted variance of the planar position
            increments over the K steps (the members' Gaussian heads): the variance of its final
            position to first order, increments independent and the heading exact, averaged
            over the two axes (the sum's trace is the same in every frame).

    Returns:
        The :class:`Prediction` of the B candidates.
    """
    n = config.model_step
    num_model_steps = num_control_steps // n
    if num_model_steps == 0:
        raise ValueError(f"{num_control_steps} control steps hold no model step of {n}")
    model: GaussianEnsemble = ensemble_from_config(config, precision)
    variables = {"params": model_state.params}
    e, b = config.ensemble_size, params.shape[0]
    in_norm, out_norm = model_state.input_normalizer, model_state.target_normalizer

    actions = target_trajectory(params, num_control_steps, ctrl_dt, controller_config)[:, : num_model_steps * n]
    actions = actions.reshape(b, num_model_steps, n * ACTION_DIM).astype(jnp.float32)
    actions_z = jnp.swapaxes((actions - in_norm.mean[STATE_DIM:]) / in_norm.std[STATE_DIM:], 0, 1)  # (K, B, 18n)
    state_mean, state_std = in_norm.mean[:STATE_DIM], in_norm.std[:STATE_DIM]

    def step(carry: tuple[Array, ...], action_z: Array) -> tuple[tuple[Array, ...], None]:
        state, pose, disagreement, position_var = carry  # (E, B, 46), (E, B, 3), (B,), (E, B)
        x = jnp.concatenate(
            [(state - state_mean) / state_std, jnp.broadcast_to(action_z, (e,) + action_z.shape)], axis=-1
        )
        out_z = model.apply(variables, x, method=GaussianEnsemble.predict_mean)  # (E, B, 49)
        if with_variance:
            _, log_std = model.apply(variables, x)
            std_xy = jnp.exp(log_std[..., :2]) * out_norm.std[:2]
            position_var = position_var + 0.5 * jnp.sum(std_xy**2, axis=-1)
        delta = out_norm.denormalize(out_z)
        pose = compose_pose(pose, delta[..., :POSE_DIM])
        return (state + delta[..., POSE_DIM:], pose, disagreement + pairwise_disagreement(out_z), position_var), None

    init = (
        jnp.broadcast_to(start_state.astype(jnp.float32), (e, b, STATE_DIM)),
        jnp.zeros((e, b, POSE_DIM), jnp.float32),
        jnp.zeros((b,), jnp.float32),
        jnp.zeros((e, b), jnp.float32),
    )
    (state, pose, disagreement_sum, position_var), _ = jax.lax.scan(step, init, actions_z)
    disagreement = disagreement_sum / num_model_steps
    member_pose = jnp.swapaxes(pose, 0, 1)  # (B, E, 3)
    final_pose = mean_pose(member_pose)
    # NaN and inf are absorbing along the rollout (the state is carried), so checking the end suffices.
    valid = (
        jnp.all(jnp.isfinite(state), axis=(0, 2))
        & jnp.all(jnp.isfinite(pose), axis=(0, 2))
        & jnp.isfinite(disagreement)
    )
    return Prediction(
        final_pose=final_pose,
        member_final_pose=member_pose,
        descriptor=task.descriptor(final_pose),
        fitness=task.fitness(final_pose),
        disagreement=disagreement,
        valid=valid,
        member_position_var=jnp.swapaxes(position_var, 0, 1) if with_variance else None,
    )

"""Figures in the style of the thesis (``promp-gym plot``).

:func:`plot_distributions` draws Fig. 2.2: the demonstrated and the reproduced
trajectory distributions of every DoF's position (top row) and velocity (bottom row)
over time, mean and +-2 standard deviations, with the task's via-points marked; for the
planar-arm tasks also the end-effector paths (Fig. 3.3, Fig. 3.5) and, where the task has a force
sensor, the measured force (Fig. 3.4).
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np

from .files import atomic_savefig

__all__ = ["rollout_states", "rollout_observations", "plot_distributions"]


def rollout_observations(policy, env_id: str, n: int, seed: int = 0, env_kwargs: dict | None = None,
                         env=None, deterministic: bool = False, infos: list | None = None) -> np.ndarray:
    """Observations ``(n, T+1, obs_dim)`` of ``n`` episodes of ``policy`` (episode ``i`` seeded ``seed + i``),
    in ``env`` if given (it is closed afterwards), else in ``gym.make(env_id, **env_kwargs)``.
    ``deterministic`` is passed to ``predict``; each episode's final ``info`` is appended to ``infos``
    if given."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer (episodes), got {n!r}")
    if env is not None and env_kwargs:   # they were ignored: the given env runs with its own arguments
        raise ValueError("env and env_kwargs: give the env made with its arguments, or env_id with env_kwargs")
    if env is not None and env_id is not None and getattr(getattr(env, "spec", None), "id", env_id) != env_id:
        raise ValueError(f"env is {env.spec.id}, not env_id {env_id!r}")
    env = gym.make(env_id, **dict(env_kwargs or {})) if env is None else env
    policy.seed(seed)
    out = []
    try:
        for i in range(n):
            obs, _ = env.reset(seed=seed + i)
            seen, state, done = [np.asarray(obs, dtype=float)], None, False
            while not done:
                act, state = policy.predict(obs, state=state, deterministic=deterministic)
                obs, _, term, trunc, info = env.step(act)
                seen.append(np.asarray(obs, dtype=float))
                done = term or trunc
            out.append(np.array(seen))
            if infos is not None:
                infos.append(info)
    finally:
        env.close()
    return np.array(out)


def rollout_states(policy, env_id: str, n: int, seed: int = 0, env_kwargs: dict | None = None) -> np.ndarray:
    """States ``(n, T+1, 2 d)`` of ``n`` episodes of ``policy`` (episode ``i`` seeded ``seed + i``)."""
    env = gym.make(env_id, **dict(env_kwargs or {}))
    return env.unwrapped.state_from_observation(rollout_observations(policy, env_id, n, seed, env=env))


def _band_row(axes, row, pairs, dt, labels, xlabel: bool = True, legend=(None, None)):
    """Mean and +-2 std of ``pairs = (demo (n, T+1, k), repro (n, T+1, k))`` on ``axes[row, :k]``; the
    ``legend`` labels of the two go on the row's first panel; panels beyond ``k`` are hidden."""
    k = pairs[0].shape[-1]
    for paths, colour, name in zip(pairs, ("tab:red", "tab:blue"), legend):
        t = np.arange(paths.shape[1]) * dt
        mean, std = paths.mean(0), paths.std(0)
        for j in range(k):
            axes[row, j].fill_between(t, mean[:, j] - 2 * std[:, j], mean[:, j] + 2 * std[:, j], color=colour,
                                      alpha=0.25, lw=0)
            axes[row, j].plot(t, mean[:, j], color=colour, lw=1.5, label=name if j == 0 else None)
    for j in range(k):
        axes[row, j].set_ylabel(labels[j])
        if xlabel:
            axes[row, j].set_xlabel("t [s]")
    for j in range(k, axes.shape[1]):
        axes[row, j].set_visible(False)


def plot_distributions(demo_states: np.ndarray, repro_states: np.ndarray, dt: float, out: str,
                       via_times=None, via_targets=None, title: str = "", units=("rad", "rad/s"),
                       task_space=None, sensors=None):
    """Fig. 2.2-style figure of demonstrations (red) and reproductions (blue), saved to ``out``.

    ``via_targets`` ``(n_via, d)`` in joint space are marked on the position panels.  Via-points
    of another dimension (the quad-link arm's end-effector targets) are marked on a third row
    when ``task_space = (demo_paths, repro_paths)`` gives the end-effector paths ``(n, T+1, k)``
    (k = the targets' dimension), and are otherwise left out with a note in the title; with no
    via-points that row shows the paths alone (box pushing's Fig. 3.3).  ``sensors = (demo, repro,
    labels)`` adds a row of sensor channels ``(n, T+1, m)`` with one axis label per channel (box
    pushing's force, Fig. 3.4).  ``units``: of the positions and velocities (axis labels).
    :return: the matplotlib ``Figure``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    d = demo_states.shape[-1] // 2
    targets = None if via_times is None or via_targets is None else np.atleast_2d(np.asarray(via_targets, dtype=float))
    if targets is not None and targets.shape[0] != np.size(via_times):
        raise ValueError(f"via_targets must have one row per via-point time ({np.size(via_times)}), got shape "
                         f"{targets.shape}")
    for name, states in (("demo_states", demo_states), ("repro_states", repro_states)):
        if np.ndim(states) != 3 or np.shape(states)[0] < 1 or np.shape(states)[-1] % 2:
            raise ValueError(f"{name} must be (n >= 1, T+1, 2 d) states, got shape {np.shape(states)}")
    if np.shape(repro_states)[-1] != np.shape(demo_states)[-1]:   # a wider repro was drawn on the wrong panels
        raise ValueError(f"demo_states and repro_states must have the same state size, got {np.shape(demo_states)[-1]} "
                         f"and {np.shape(repro_states)[-1]}")
    joint_space = targets is not None and targets.shape[1] == d
    k = 0
    if task_space is not None:
        task_space = [np.asarray(p, dtype=float) for p in task_space]
        k = task_space[0].shape[-1]
        if len(task_space) != 2 or task_space[1].shape[-1] != k or (targets is not None and targets.shape[1] != k):
            raise ValueError("task_space must be (demo_paths, repro_paths) of shape (n, T+1, k), k = the via-points' "
                             f"dimension, got shapes {[p.shape for p in task_space]}")
    m = 0
    if sensors is not None:
        if len(sensors) != 3:
            raise ValueError("sensors must be (demo_channels, repro_channels, labels)")
        s_demo, s_repro = (np.asarray(x, dtype=float) for x in sensors[:2])
        m = s_demo.shape[-1]
        if s_demo.ndim != 3 or s_repro.ndim != 3 or s_repro.shape[-1] != m or len(sensors[2]) != m or m == 0:
            raise ValueError("sensors must be (demo (n, T+1, m), repro (n, T+1, m), m labels) with m >= 1, got shapes "
                             f"{s_demo.shape}, {s_repro.shape} and {len(sensors[2])} labels")
    n_cols = max(d, k, m)
    n_rows = 2 + bool(k) + bool(m)
    fig = Figure(figsize=(4.5 * n_cols, 3 * n_rows), dpi=110)
    FigureCanvasAgg(fig)
    axes = fig.subplots(n_rows, n_cols, squeeze=False, sharex=True)
    pairs = (demo_states, repro_states)
    _band_row(axes, 0, [x[..., :d] for x in pairs], dt, [f"q{j + 1} [{units[0]}]" for j in range(d)], xlabel=False,
              legend=(f"demonstrations ({len(demo_states)})", f"ProMP reproduction ({len(repro_states)})"))
    _band_row(axes, 1, [x[..., d:2 * d] for x in pairs], dt, [f"qdot{j + 1} [{units[1]}]" for j in range(d)])
    if k:
        _band_row(axes, 2, task_space, dt, [f"end-effector {'xz'[j] if k == 2 else j + 1} [m]" for j in range(k)])
        if targets is not None:
            for j in range(k):
                axes[2, j].plot(via_times, targets[:, j], "ks", ms=5, label="via-points" if j == 0 else None)
            axes[2, 0].legend(loc="best", fontsize=8)
    if m:
        _band_row(axes, n_rows - 1, (s_demo, s_repro), dt, list(sensors[2]))
    if joint_space:
        for j in range(d):
            axes[0, j].plot(via_times, targets[:, j], "ks", ms=5, label="via-points" if j == 0 else None)
    axes[0, 0].legend(loc="best", fontsize=8)
    if targets is not None and not joint_space and not k:
        title = (title + "  " if title else "") + f"(via-points: {targets.shape[1]}-D task-space targets, not drawn)"
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    atomic_savefig(fig, out)
    return fig

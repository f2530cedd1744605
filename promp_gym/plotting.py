"""Figures in the style of the thesis (``promp-gym plot``).

:func:`plot_distributions` draws Fig. 2.2: the demonstrated and the reproduced
trajectory distributions of every DoF's position (top row) and velocity (bottom row)
over time, mean and +-2 standard deviations, with the task's via-points marked.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np

__all__ = ["rollout_states", "plot_distributions"]


def rollout_states(policy, env_id: str, n: int, seed: int = 0, env_kwargs: dict | None = None) -> np.ndarray:
    """States ``(n, T+1, 2 d)`` of ``n`` episodes of ``policy`` (episode ``i`` seeded ``seed + i``)."""
    env = gym.make(env_id, **dict(env_kwargs or {}))
    base = env.unwrapped
    policy.seed(seed)
    out = []
    try:
        for i in range(n):
            obs, _ = env.reset(seed=seed + i)
            ys, state, done = [base.state_from_observation(obs)], None, False
            while not done:
                act, state = policy.predict(obs, state=state)
                obs, _, term, trunc, _ = env.step(act)
                ys.append(base.state_from_observation(obs))
                done = term or trunc
            out.append(np.array(ys))
    finally:
        env.close()
    return np.array(out)


def plot_distributions(demo_states: np.ndarray, repro_states: np.ndarray, dt: float, out: str,
                       via_times=None, via_targets=None, title: str = "", units=("rad", "rad/s")) -> None:
    """Fig. 2.2-style figure of demonstrations (red) and reproductions (blue), saved to ``out``.

    ``via_targets`` ``(n_via, d)`` in joint space are marked on the position panels; via-points of
    another dimension (the quad-link arm's end-effector targets) cannot be drawn there, and the
    figure says so.  ``units``: of the positions and velocities (axis labels).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    d = demo_states.shape[-1] // 2
    fig = Figure(figsize=(4.5 * d, 6), dpi=110)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, d, squeeze=False, sharex=True)
    for states, colour, label in ((demo_states, "tab:red", f"demonstrations ({len(demo_states)})"),
                                  (repro_states, "tab:blue", f"ProMP reproduction ({len(repro_states)})")):
        t = np.arange(states.shape[1]) * dt
        mean, std = states.mean(0), states.std(0)
        for j in range(d):
            for row, col in ((0, j), (1, d + j)):
                ax = axes[row, j]
                ax.fill_between(t, mean[:, col] - 2 * std[:, col], mean[:, col] + 2 * std[:, col],
                                color=colour, alpha=0.25, lw=0)
                ax.plot(t, mean[:, col], color=colour, lw=1.5, label=label if (row, j) == (0, 0) else None)
    targets = None if via_times is None or via_targets is None else np.atleast_2d(np.asarray(via_targets, dtype=float))
    joint_space = targets is not None and targets.shape[1] == d
    for j in range(d):
        if joint_space:
            axes[0, j].plot(via_times, targets[:, j], "ks", ms=5, label="via-points" if j == 0 else None)
        axes[0, j].set_ylabel(f"q{j + 1} [{units[0]}]")
        axes[1, j].set_ylabel(f"qdot{j + 1} [{units[1]}]")
        axes[1, j].set_xlabel("t [s]")
    axes[0, 0].legend(loc="best", fontsize=8)
    if targets is not None and not joint_space:
        title = (title + "  " if title else "") + f"(via-points: {targets.shape[1]}-D task-space targets, not drawn)"
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out)

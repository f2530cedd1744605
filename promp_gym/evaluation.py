"""The evaluation harness behind ``promp-gym evaluate``: success rates per task.

A row reports the task, the number of episodes, the success rate with its 95% Wilson
score interval, the mean return and the wall-clock throughput in episodes per second; for
the model-free controllers also the fraction of steps the correction controller dominated;
and, where the thesis reports a figure for the task (``TASKS[task]["thesis"]``), that figure
next to the same quantity measured on these episodes (``row["thesis"]``).  The thesis gives no
success rates for these tasks: ViaPoint-v0 is compared by Table 2.2's cost over the optimal
controller's, QuadLinkViaPoint-v1 by the fraction of time the correction controller acts
(Sec. 3.4.4); BoxPushing-v1 has no number in the thesis (Sec. 3.4.2-3.4.3 are figures).
"""
from __future__ import annotations

import glob
import importlib
import os
import time

import gymnasium as gym
import numpy as np

from .core.checks import count
from .core.checks import seed as check_seed

__all__ = ["wilson_interval", "evaluate", "evaluate_shipped", "format_table", "thesis_comparison", "correction_fraction"]


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054):
    """95% Wilson score interval ``(low, high)`` of a success rate (Wilson 1927)."""
    n = count("n", n)
    successes = count("successes", successes, minimum=0)
    if not 0 <= successes <= n:
        raise ValueError(f"successes must lie in [0, n={n}], got {successes!r}")
    p = successes / n
    den = 1 + z ** 2 / n
    centre = (p + z ** 2 / (2 * n)) / den
    half = z * np.sqrt(p * (1 - p) / n + z ** 2 / (4 * n ** 2)) / den
    # the closed form's bound at 0 or n successes is exactly 0 or 1 (rounding left 3.5e-18 for 0 of 100)
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


def _task_name(env_id) -> str:
    """``"promp_gym/ViaPoint"`` of ``"promp_gym/ViaPoint-v0"`` (the ID without its version)."""
    head, _, version = str(env_id).rpartition("-v")
    return head if head and version.isdigit() else str(env_id)


def evaluate(policy, env_id: str | None = None, n_episodes: int = 100, seed: int = 0,
             env_kwargs: dict | None = None, deterministic: bool = False) -> dict:
    """Run ``n_episodes`` of ``policy`` and summarise them.

    ``policy`` is a :class:`~promp_gym.policy.ProMPPolicy` or anything with SB3's
    ``predict(obs, state, deterministic)`` (then pass ``env_id``).

    Episode ``i`` is reset with seed ``seed + i``; the policy's noise is reseeded with
    ``seed`` (a ProMPPolicy's ``seed()``; an SB3 model's ``set_random_seed()``, which seeds torch's
    sampling).  Sampling the controller noise (``deterministic=False``) is the default
    because the stochastic controller is what reproduces the distribution.

    :return: dict with ``task``, ``episodes``, ``success_rate``, ``ci95``, ``mean_return``,
        ``std_return``, ``episodes_per_second``, ``unstable``, the mean of every numeric
        final-step info (``info_means``) and, for policies that report it (the model-free
        controllers), ``correction_fraction``: the fraction of steps at which the correction
        controller of Eq. 3.23-3.25 dominated.
    """
    count("n_episodes", n_episodes)
    seed = check_seed(seed)
    own = getattr(policy, "env_id", None)
    if env_id is not None and isinstance(own, str) and _task_name(env_id) != _task_name(own):
        # (another version of the same task runs: e.g. a v0 policy checked on v1's reading)
        raise ValueError(f"env_id {env_id!r}: the policy is for {own!r}, another task (its controller, "
                         "observations and actions are that task's); evaluate it on its own task")
    env_id = env_id or own
    if env_id is None:
        raise ValueError("env_id is needed: the policy names no task (only a ProMPPolicy does)")
    kwargs = dict(getattr(policy, "env_kwargs", {}) if env_kwargs is None else env_kwargs)
    env = gym.make(env_id, **kwargs)
    # an SB3 model's ``seed`` is the int (or None) it was built with, not a method
    reseed = getattr(policy, "set_random_seed", None) or getattr(policy, "seed", None)
    if callable(reseed):
        reseed(seed)
    if hasattr(policy, "reset_statistics"):
        policy.reset_statistics()
    returns, successes, unstable, infos = [], 0, 0, {}
    start = time.perf_counter()
    try:
        for i in range(int(n_episodes)):
            obs, _ = env.reset(seed=int(seed) + i)
            state, ret, done, info = None, 0.0, False, {}
            while not done:
                act, state = policy.predict(obs, state=state, deterministic=deterministic)
                obs, rew, term, trunc, info = env.step(act)
                ret += float(rew)
                done = term or trunc
            returns.append(ret)
            successes += bool(info.get("is_success", False))
            unstable += bool(info.get("sim_unstable", False))
            for k, v in info.items():
                if isinstance(v, (bool, int, float, np.floating, np.integer)) and k != "is_success":
                    infos.setdefault(k, []).append(float(v))
    finally:
        env.close()
    elapsed = time.perf_counter() - start
    lo, hi = wilson_interval(successes, int(n_episodes))
    row = {"task": env_id, "episodes": int(n_episodes), "success_rate": successes / n_episodes,
           "ci95": [lo, hi], "mean_return": float(np.mean(returns)), "std_return": float(np.std(returns)),
           "episodes_per_second": n_episodes / elapsed, "unstable": unstable,
           "info_means": {k: float(np.mean(v)) for k, v in infos.items()}}
    fraction = getattr(policy, "correction_fraction", None)
    if fraction is not None:
        row["correction_fraction"] = float(fraction)
    if kwargs:
        row["env_kwargs"] = kwargs   # not the task as registered: format_table marks the row
    comparison = thesis_comparison(row, env.unwrapped, policy)
    if comparison is not None:
        row["thesis"] = comparison
    return row


def correction_fraction(row: dict, env) -> float | None:
    """The fraction of steps at which the correction controller dominated; None for a policy that has
    no correction controller (anything but the model-free controllers, e.g. an SB3 model)."""
    return None if "correction_fraction" not in row else float(row["correction_fraction"])


def thesis_comparison(row: dict, env, policy=None) -> dict | None:
    """``{"quantity", "measured", "thesis", "format", "source"}`` for a row of a task whose
    ``TASKS`` entry has a ``"thesis"`` figure; None otherwise, or when the policy does not have
    the quantity (the task's ``measure`` returns None).

    The figure is the thesis's for an imitation policy on the task as registered.  For a row run
    with other env arguments (``row["env_kwargs"]``), a ``policy`` that is not a ProMPPolicy (an SB3
    model), or a ProMPPolicy refined by RL, learned from a
    demonstrator with other arguments, or fitted with other settings than the figure's (the task's
    shipped fit with the spec's ``"fit"``, e.g. ``{"regularization": "ridge"}``, against
    ``metadata["training"]["fit"]`` and its number of demonstrations: :func:`_other_fit`), the
    quantity is still measured but ``"thesis"`` is None and ``"not_comparable"`` says why.
    """
    from .tasks import TASKS

    spec = TASKS.get(row["task"], {}).get("thesis")
    if spec is None:
        return None
    module, func = spec["measure"].split(":")
    measured = getattr(importlib.import_module(module), func)(row, env)
    if measured is None:
        return None
    out = {"quantity": spec["quantity"], "measured": float(measured), "thesis": float(spec["value"]),
           "format": spec["format"], "source": spec["source"]}
    metadata = (getattr(policy, "metadata", None) or {}) if policy is not None else {}
    training = metadata.get("training", {})
    fit = training.get("fit")   # (a policy without a record of its fit is taken as it is)
    from .policy import ProMPPolicy

    why = ("another variant of the task" if row.get("env_kwargs") else
           "not a ProMP policy" if policy is not None and not isinstance(policy, ProMPPolicy) else
           "refined by RL" if "refinement" in training or "refinement" in metadata else
           "another demonstrator" if training.get("demonstrator_kwargs") else
           "other fit settings" if fit is not None and _other_fit(row["task"], spec, fit, training) else None)
    if why:
        out["thesis"], out["not_comparable"] = None, why
    return out


def _other_fit(task: str, spec: dict, fit: dict, training: dict) -> bool:
    """Whether a recorded fit differs from the one the thesis figure stands for: the task's shipped fit
    settings (``TASKS[task]["fit"]``: basis, width, number of demonstrations; the demonstration seed may
    differ, that is a replication) with the figure's own (``spec["fit"]``); any other setting given
    (a jerk weight, a prior, ``alpha``) differs too.  ``n_basis=5`` or 5 demonstrations were shown
    next to the thesis's 1.135 as if comparable."""
    from .tasks import TASKS

    shipped = TASKS.get(task, {}).get("fit", {})
    want = {k: v for k, v in shipped.items() if k not in ("seed", "kind", "primitives", "n_demos")}
    want.update(spec.get("fit", {}))
    if any(fit.get(k) != v for k, v in want.items()):
        return True
    if any(k not in want and v is not None for k, v in fit.items()):
        return True
    n_demos = shipped.get("n_demos")
    return n_demos is not None and training.get("demonstrations") not in (None, n_demos)


def _thesis_cell(comp: dict | None) -> str:
    if comp is None:
        return "-"
    fmt = (lambda v: f"{100 * v:.1f}%") if comp["format"] == "percent" else (lambda v: f"{v:.3f}")
    if comp["thesis"] is None:
        return f"{comp['quantity']} {fmt(comp['measured'])} (no thesis figure: {comp['not_comparable']})"
    return f"{comp['quantity']} {fmt(comp['measured'])} (thesis {fmt(comp['thesis'])}, {comp['source']})"


def default_policies_dir(file: str | None = None) -> str:
    """Where the shipped policies are looked for when no folder is given.

    ``policies`` in the working directory if it holds policy files (``*.npz``; with ``file``: that
    file), as at the repository root where the README's commands run; else the ``policies/`` of
    the source checkout the package is imported from (an editable install, ``pip install -e .``:
    its ``pyproject.toml`` sits beside the package); else ``policies`` (the caller's error then
    says what to do).  A wheel does not carry the policy files: they are versioned with the
    repository.
    """
    def holds(folder):
        return os.path.isfile(os.path.join(folder, file)) if file else bool(glob.glob(os.path.join(folder, "*.npz")))

    if holds("policies"):
        return "policies"
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    checkout = os.path.join(root, "policies")
    if holds(checkout) and os.path.isfile(os.path.join(root, "pyproject.toml")):
        return checkout
    return "policies"


def evaluate_shipped(policies_dir: str | None = None, tasks=None, n_episodes: int = 100, seed: int = 0,
                     errors: list | None = None) -> list:
    """Evaluate every ``policies_dir/<Task>-vN.npz`` (or only those of ``tasks``).

    :param policies_dir: the folder; ``None`` (default): :func:`default_policies_dir`.
    :param errors: ``None`` (default): a file that cannot be loaded raises its ``ValueError``.  A
        list: such a file is skipped and ``(path, message)`` appended, so one broken file does not
        hide the other rows (``promp-gym evaluate`` prints them and exits with status 1).
    """
    from .policy import ProMPPolicy

    hint = ""
    if policies_dir is None:
        policies_dir, hint = default_policies_dir(), " (run from the repository root or pass --policies)"
    if not os.path.isdir(policies_dir):
        raise ValueError(f"policies_dir {policies_dir!r} is not a folder{hint}")
    # checked here, before any file is read, so that a bad argument is not reported as a bad file
    if isinstance(tasks, str):   # a substring test against the task IDs, then "no policy for ['p', 'r', ...]"
        raise TypeError(f"tasks must be a list of task IDs, got the string {tasks!r}: pass [{tasks!r}]")
    count("seed", seed, minimum=0)
    count("n_episodes", n_episodes)
    rows = []
    for path in sorted(glob.glob(os.path.join(policies_dir, "*.npz"))):
        try:
            if tasks and ProMPPolicy.read_metadata(path).get("task") not in tasks:
                continue   # another task's file (one whose metadata cannot be read is reported below)
            policy = ProMPPolicy.load(path, seed=seed)
        except (ValueError, TypeError) as exc:
            # TypeError: a file whose arrays do not fit its task's env (e.g. a model-based file of a task
            # without a plant model); named here, so that one such file neither stops nor hides the rest
            if errors is None:
                if isinstance(exc, ValueError):
                    raise      # load's errors name the file
                raise ValueError(f"{path}: {exc}") from exc
            errors.append((path, str(exc)))
            continue
        row = evaluate(policy, n_episodes=n_episodes, seed=seed)
        row["policy_file"] = path
        row["policy"] = os.path.basename(path)[: -len(".npz")]
        row["success_at_save"] = policy.metadata.get("success_rate")
        rows.append(row)
    if tasks:
        found = {r["task"] for r in rows}
        missing = [t for t in tasks if t not in found]
        if missing:
            skipped = "".join(f"; skipped {path}: {message}" for path, message in (errors or []))
            from .tasks import TASKS

            unfitted = [t for t in missing if "fit" not in TASKS.get(t, {"fit": None})]
            why = (f" ({', '.join(unfitted)} has none by design: promp-gym train and the scripts fit its policies "
                   f"afresh; pass --policies FOLDER for one of those)" if unfitted else "")
            raise ValueError(f"no shipped policy under {policies_dir!r} for {missing}{why}{skipped}")
    return rows


def format_table(rows: list) -> str:
    """The table ``promp-gym evaluate`` prints."""
    corr = any("correction_fraction" in r for r in rows)
    thesis = any(r.get("thesis") for r in rows)
    width = max([24] + [len(r["task"]) + (4 if r.get("env_kwargs") else 0) for r in rows])
    pw = max([22] + [len(str(r.get("policy", "-"))) for r in rows])
    head = (f"{'task':<{width}} {'policy':<{pw}} {'episodes':>8} {'success':>8} {'95% CI':>15} {'mean return':>13} "
            f"{'episodes/s':>11}" + (f" {'correction':>10}" if corr else "")
            + ("  measured vs thesis" if thesis else ""))
    lines = [head, "-" * len(head)]
    keys = [(r["task"], ", ".join(f"{k}={v}" for k, v in r["env_kwargs"].items())) if r.get("env_kwargs") else None
            for r in rows]
    variants = list(dict.fromkeys(k for k in keys if k))   # distinct (task, env arguments), one footnote each
    for r, key in zip(rows, keys):
        lo, hi = r["ci95"]
        task = r["task"] + (f" *{variants.index(key) + 1}" if key else "")
        line = (f"{task:<{width}} {str(r.get('policy', '-')):<{pw}} {r['episodes']:>8d} {100 * r['success_rate']:>7.1f}% "
                f"{f'[{100 * lo:.1f}, {100 * hi:.1f}]':>15} {r['mean_return']:>13.5g} {r['episodes_per_second']:>11.1f}")
        if corr:
            line += f" {100 * r['correction_fraction']:>9.2f}%" if "correction_fraction" in r else f" {'-':>10}"
        if thesis:
            line += f"  {_thesis_cell(r.get('thesis'))}"
        lines.append(line)
    for i, (task, settings) in enumerate(variants, 1):
        lines.append(f"*{i} {task} with {settings}")
    return "\n".join(lines)

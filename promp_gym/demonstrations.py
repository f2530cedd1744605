"""Demonstrations: episodes of a task's environment recorded from its demonstrator.

A :class:`DemonstrationSet` holds whole episodes -- observations ``(T+1, obs_dim)`` (a
goal-conditioned task's dict observations flattened to ``[observation, achieved_goal,
desired_goal]``, so the joint state stays first; not gymnasium's ``spaces.flatten`` order, which
sorts the keys and puts the goals first),
actions ``(T, act_dim)``, rewards ``(T,)`` and the final step's scalar infos -- and
saves them as ``.npz`` (no pickle) with a JSON metadata entry saying how they were
made (task, environment arguments, demonstrator arguments, seed).
"""
from __future__ import annotations

import importlib
import json
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from .core.checks import seed as check_seed
from .files import ARCHIVE_ERRORS, atomic_save_npz, header_number, npz_problem, open_npz

__all__ = ["DemonstrationSet", "collect_demonstrations", "collect_demonstration_sets", "make_demonstrator",
           "atomic_save_npz", "npz_problem"]

_FORMAT = "promp-gym-demonstrations"


def _check_task(env_id) -> None:
    """A ValueError naming the known tasks unless ``env_id`` is one (``promp_gym.tasks.TASKS``)."""
    from .tasks import TASKS

    if env_id in TASKS:
        return
    hint = ""
    if isinstance(env_id, str) and f"promp_gym/{env_id}" in TASKS:
        hint = f" (did you mean 'promp_gym/{env_id}'?)"
    raise ValueError(f"env_id must be one of {sorted(TASKS)}, got {env_id!r}{hint}")


def make_demonstrator(env_id: str, env, **kwargs):
    """The demonstrator registered for ``env_id`` (see ``promp_gym.tasks.TASKS``)."""
    from .tasks import TASKS

    _check_task(env_id)
    module, func = TASKS[env_id]["demonstrator"].split(":")
    return getattr(importlib.import_module(module), func)(env, **kwargs)


@dataclass
class DemonstrationSet:
    """Recorded episodes of one task.

    :param episodes: list of dicts with ``observations``, ``actions``, ``rewards`` and ``infos``
        (dict of the final step's scalar infos).
    :param env_id: the task.
    :param dt: control step of the environment in seconds.
    :param n_dof: number of DoFs; positions are ``observations[:, :n_dof]``.
    :param metadata: how the set was produced.
    """

    episodes: list
    env_id: str
    dt: float
    n_dof: int
    metadata: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.episodes)

    def __repr__(self) -> str:
        # one line: the dataclass's repr printed every array of every episode (315,169 characters for 30)
        steps = sorted({len(ep.get("actions", ())) for ep in self.episodes if isinstance(ep, dict)})
        span = f"{steps[0]}" if len(steps) == 1 else f"{steps[0]}-{steps[-1]}" if steps else "0"
        return (f"DemonstrationSet({self.env_id!r}, {len(self.episodes)} episodes of {span} steps, dt={self.dt:g}, "
                f"n_dof={self.n_dof})")

    def __iter__(self):
        """Iterate over the episodes (dicts, see the class docstring)."""
        return iter(self.episodes)

    def __getitem__(self, index):
        """``demos[i]`` is episode ``i`` (a dict); ``demos[a:b]``, ``demos[[i, j]]`` or a boolean
        mask give a new :class:`DemonstrationSet` of those episodes, whose metadata records the
        selected indices of this set (``metadata["selected"]``), so a fit on a subset says so.
        """
        if isinstance(index, (int, np.integer)) and not isinstance(index, (bool, np.bool_)):
            return self.episodes[index]
        n = len(self.episodes)
        if isinstance(index, slice):
            picked = list(range(n))[index]
        else:
            arr = np.asarray(index)
            if arr.dtype == bool:
                if arr.shape != (n,):
                    raise IndexError(f"a boolean mask must have shape ({n},), got {arr.shape}")
                picked = np.flatnonzero(arr).tolist()
            elif arr.ndim == 1 and (arr.dtype.kind in "iu" or arr.size == 0):
                bad = [int(i) for i in arr if not -n <= int(i) < n]
                if bad:
                    raise IndexError(f"episode indices must lie in [-{n}, {n}), got {bad}")
                picked = [int(i) % n for i in arr]
            else:
                raise TypeError(f"index must be an int, a slice, a list of ints or a boolean mask, "
                                f"got {type(index).__name__}")
        prior = self.metadata.get("selected")
        selected = [prior[i] for i in picked] if prior is not None else picked
        return DemonstrationSet([self.episodes[i] for i in picked], self.env_id, self.dt, self.n_dof,
                                {**self.metadata, "selected": selected})

    def positions(self) -> list:
        """Joint positions of every episode: list of ``(T_i + 1, n_dof)`` arrays."""
        return [ep["observations"][:, : self.n_dof] for ep in self.episodes]

    def states(self) -> list:
        """``y = [q, qdot]`` of every episode: list of ``(T_i + 1, 2 n_dof)`` arrays."""
        return [ep["observations"][:, : 2 * self.n_dof] for ep in self.episodes]

    def actions(self) -> list:
        return [ep["actions"] for ep in self.episodes]

    def success_rate(self) -> float:
        """Fraction of the episodes whose final ``info`` says ``is_success``; ``ValueError`` for an empty set."""
        if not self.episodes:
            raise ValueError("the demonstration set is empty: it has no success rate")
        return float(np.mean([bool(ep["infos"].get("is_success", False)) for ep in self.episodes]))

    def save(self, path: str) -> None:
        """Write the set to ``path`` (npz, no pickle; atomically).  ``metadata`` may not hold the file's
        own header fields (format, version, env_id, dt, n_dof, n_episodes) with other values: they
        would be what :meth:`load` believes (``n_episodes: 1`` reloaded a 3-episode set as one)."""
        header = {"format": _FORMAT, "version": 1, "env_id": self.env_id, "dt": self.dt, "n_dof": self.n_dof,
                  "n_episodes": len(self.episodes)}
        clash = sorted(k for k in set(header) & set(self.metadata) if self.metadata[k] != header[k])
        if clash:
            raise ValueError(f"metadata entries {clash} are the file's own header fields and differ from the set's "
                             f"({', '.join(f'{k}={header[k]!r}' for k in clash)}); rename them")
        arrays = {"metadata": np.array(json.dumps({**self.metadata, **header}))}
        for i, ep in enumerate(self.episodes):
            arrays[f"ep{i:05d}_observations"] = ep["observations"]
            arrays[f"ep{i:05d}_actions"] = ep["actions"]
            arrays[f"ep{i:05d}_rewards"] = ep["rewards"]
            arrays[f"ep{i:05d}_infos"] = np.array(json.dumps(ep["infos"]))
        atomic_save_npz(path, arrays)

    @classmethod
    def load(cls, path: str) -> "DemonstrationSet":
        try:
            with open_npz(path) as data:
                meta = json.loads(str(data["metadata"]))
                if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
                    got = meta.get("format") if isinstance(meta, dict) else f"a JSON {type(meta).__name__}"
                    raise ValueError(f"{path} is not a promp-gym demonstration file (format {got!r})")
                n_episodes = meta.get("n_episodes")
                if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 0:
                    raise ValueError(f"{path} is not a valid promp-gym demonstration file (n_episodes "
                                     f"{n_episodes!r}; the file is corrupted)")
                stored = sum(1 for k in data.files if k.startswith("ep") and k.endswith("_observations"))
                if stored != n_episodes:
                    # (a header saying 3 of 4 stored episodes loaded 3, silently)
                    raise ValueError(f"{path} is not a valid promp-gym demonstration file (its header counts "
                                     f"{n_episodes} episodes, it stores {stored}; the file is corrupted)")
                episodes = []
                for i in range(n_episodes):
                    episodes.append({k: data[f"ep{i:05d}_{k}"] for k in ("observations", "actions", "rewards")})
                    infos = json.loads(str(data[f"ep{i:05d}_infos"]))
                    if not isinstance(infos, dict):
                        raise ValueError(f"{path} is not a valid promp-gym demonstration file (episode {i}'s infos "
                                         f"are a JSON {type(infos).__name__}, not an object; the file is corrupted)")
                    episodes[-1]["infos"] = infos
        except FileNotFoundError:
            raise
        except ARCHIVE_ERRORS as exc:
            raise ValueError(f"cannot read demonstrations from {path}: truncated or not a promp-gym "
                             f"demonstration file ({type(exc).__name__}: {exc})") from None
        except ValueError as exc:
            if "promp-gym demonstration file" in str(exc) or "not an npz archive" in str(exc):
                raise
            # numpy's own ValueErrors: object arrays (pickle), bad headers
            raise ValueError(f"cannot read demonstrations from {path}: truncated or not a promp-gym "
                             f"demonstration file ({npz_problem(path) or exc})") from None
        missing = [k for k in ("env_id", "dt", "n_dof") if k not in meta]
        if missing:
            raise ValueError(f"demonstration file {path} has incomplete metadata (missing {missing})")
        # the header fields are checked like a policy file's (a version 99, an env_id 3 or a dt of -0.01,
        # 0 or NaN loaded; dt "x" failed without naming the file)
        version = meta.get("version")
        if isinstance(version, bool) or not isinstance(version, int) or version < 1:
            raise ValueError(f"demonstration file {path} has an unreadable format version {version!r} (the file is "
                             "corrupted)")
        if version > 1:
            raise ValueError(f"demonstration file {path} has format version {version}, this promp-gym reads 1; "
                             "upgrade promp-gym")
        if not isinstance(meta["env_id"], str):
            raise ValueError(f"demonstration file {path} names its task as {meta['env_id']!r}, not an env ID string")
        header_number(path, "demonstration file", meta, "dt", integer=False)
        n_dof = meta["n_dof"]
        if isinstance(n_dof, bool) or not isinstance(n_dof, int) or n_dof < 1:
            raise ValueError(f"demonstration file {path}: n_dof {n_dof!r} is not a positive integer "
                             "(the file is corrupted)")
        widths = set()
        for i, ep in enumerate(episodes):
            obs, act, rew = (np.asarray(ep[k]) for k in ("observations", "actions", "rewards"))
            for name, a in (("observations", obs), ("actions", act), ("rewards", rew)):
                if a.dtype.kind not in "fiu" or not np.all(np.isfinite(a)):
                    what = f"{a.dtype} values" if a.dtype.kind not in "fiu" else "non-finite values"
                    raise ValueError(f"demonstration file {path}: episode {i} holds {name} as {what}, not finite "
                                     "real numbers (the file is corrupted)")
            if obs.ndim != 2 or act.ndim != 2 or obs.shape[0] != act.shape[0] + 1 or rew.shape != (act.shape[0],):
                raise ValueError(f"demonstration file {path}: episode {i} has observations {obs.shape}, actions "
                                 f"{act.shape} and rewards {rew.shape}; an episode of T steps has T + 1 observation "
                                 f"rows, T action rows and T rewards (the file is corrupted)")
            if obs.shape[1] < 2 * n_dof:
                raise ValueError(f"demonstration file {path}: episode {i} has {obs.shape[1]} observation columns, "
                                 f"fewer than the 2 x {n_dof} of its state (the file is corrupted)")
            widths.add((obs.shape[1], act.shape[1]))
        if len(widths) > 1:
            raise ValueError(f"demonstration file {path}: its episodes have different observation/action widths "
                             f"{sorted(widths)} (the file is corrupted)")
        extra = {k: v for k, v in meta.items() if k not in ("format", "version", "env_id", "dt", "n_dof", "n_episodes")}
        return cls(episodes, meta["env_id"], float(meta["dt"]), int(meta["n_dof"]), extra)


def _scalar_infos(info: dict) -> dict:
    out = {}
    for k, v in info.items():
        if isinstance(v, (bool, np.bool_)):
            out[k] = bool(v)
        elif isinstance(v, (int, float, np.integer, np.floating)):
            out[k] = float(v)
        elif isinstance(v, np.ndarray) and v.size <= 64:
            out[k] = np.asarray(v, dtype=float).tolist()
    return out


def _observation_vector(obs) -> np.ndarray:
    """An observation as one float vector; GoalEnv dicts as ``[observation, achieved_goal, desired_goal]``."""
    if isinstance(obs, dict):
        return np.concatenate([np.asarray(obs[k], dtype=float).ravel()
                               for k in ("observation", "achieved_goal", "desired_goal")])
    return np.asarray(obs, dtype=float)


def collect_demonstrations(env_id: str, n: int = 50, seed: int = 0, env_kwargs: dict | None = None,
                           demonstrator_kwargs: dict | None = None) -> DemonstrationSet:
    """Run the task's demonstrator for ``n`` episodes.

    Episode ``i`` is reset with seed ``seed + i``, so the same seed gives the same set and a
    prefix of a larger set equals a smaller set.  Two seeds closer than ``n`` share episodes
    (seeds 0 and 1 share ``n - 1`` of them): for independent sets, e.g. a pilot and a
    measurement, use seeds at least ``n`` apart.

    :param env_id: a registered ``promp_gym/<Task>-vN``.
    :param n: number of episodes (>= 1).
    :param env_kwargs: arguments of ``gym.make``.
    :param demonstrator_kwargs: arguments of the task's demonstrator (e.g. ``bias``).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    seed = check_seed(seed)
    _check_task(env_id)
    env_kwargs = dict(env_kwargs or {})
    demonstrator_kwargs = dict(demonstrator_kwargs or {})
    env = gym.make(env_id, **env_kwargs)
    try:
        base = env.unwrapped
        demo = make_demonstrator(env_id, base, **demonstrator_kwargs)
        episodes = []
        for i in range(int(n)):
            obs, _ = env.reset(seed=int(seed) + i)
            observations, actions, rewards = [_observation_vector(obs)], [], []
            t, done, info = 0, False, {}
            while not done:
                act = demo.act(obs, t)
                obs, rew, term, trunc, info = env.step(act)
                observations.append(_observation_vector(obs))
                actions.append(np.asarray(act, dtype=float))
                rewards.append(float(rew))
                t += 1
                done = term or trunc
            episodes.append({"observations": np.array(observations, dtype=float),
                             "actions": np.array(actions, dtype=float),
                             "rewards": np.array(rewards), "infos": _scalar_infos(info)})
        meta = {"seed": int(seed), "env_kwargs": env_kwargs, "demonstrator_kwargs": demonstrator_kwargs,
                "demonstrator": type(demo).__name__}
        return DemonstrationSet(episodes, env_id, float(base.dt), int(base.n_dof), meta)
    finally:
        env.close()


#: seed step between a task's demonstration sets: set ``k`` (in the order of the task's
#: ``demonstration_sets``) is recorded with seed ``seed + SET_SEED_STRIDE * k``, so the sets
#: share no episode seeds (sets have fewer than 1000 episodes).
SET_SEED_STRIDE = 1000


def collect_demonstration_sets(env_id: str, names=None, seed: int = 0) -> dict:
    """Record a task's named demonstration sets (``TASKS[env_id]["demonstration_sets"]``).

    :param names: the sets to record (default all), e.g. ``["box_2m", "box_3m", "no_box"]``.
    :param seed: base seed; set ``k`` of the task's list uses ``seed + 1000 k`` (its episodes
        ``seed + 1000 k + i``), whichever sets are asked for.  So base seeds closer than a set's
        size share episodes (seeds 0 and 1 share all but one of each set); independent
        recordings need base seeds at least ``len(set)`` apart and off the other sets' ranges,
        e.g. multiples of 100 000.
    :return: dict name -> :class:`DemonstrationSet` (its metadata also has ``set_name``).
    """
    from .tasks import TASKS

    seed = check_seed(seed)   # (before the arithmetic: 1.7 recorded seed 1, -1 the angle set from 999)
    _check_task(env_id)
    sets = TASKS[env_id].get("demonstration_sets")
    if not sets:
        raise ValueError(f"task {env_id!r} has no named demonstration sets")
    order = list(sets)
    if isinstance(names, str):
        raise ValueError(f"names must be a list of set names, got the string {names!r}; pass [{names!r}]")
    names = order if names is None else list(names)
    if not names:
        raise ValueError(f"names must name at least one of {order} (or be None: all)")
    unknown = [n for n in names if n not in sets]
    if unknown:
        raise ValueError(f"names: unknown demonstration sets {unknown} of {env_id!r}; known: {order}")
    out = {}
    for name in names:
        cfg = sets[name]
        demos = collect_demonstrations(env_id, n=int(cfg["n_demos"]), seed=seed + SET_SEED_STRIDE * order.index(name),
                                       env_kwargs=cfg.get("env_kwargs"),
                                       demonstrator_kwargs=cfg.get("demonstrator_kwargs"))
        demos.metadata["set_name"] = name
        out[name] = demos
    return out

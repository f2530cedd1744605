"""``promp-gym demos | fit | train | evaluate | plot | render``.

* ``promp-gym demos TASK --n 200 --seed 0 --out demos.npz``: record demonstrations (``--set NAME``:
  one of the task's named sets, as ``fit`` records it).
* ``promp-gym fit TASK [--demos FILE]``: fit a ProMP with the task's settings, measure its
  success rate and write ``policies/<Task>-vN.npz`` (this regenerates the shipped policy);
  for the model-free tasks one primitive per demonstration set (``--demos`` once per set).
* ``promp-gym train TASK [--algo power|reps|cmaes|ppo] [--episodes N] [--seed S]``:
  demonstrations -> fit -> episodic RL refinement -> ``policies/<Task>-vN.refined.npz``;
  prints the evaluation row before and after refinement.
* ``promp-gym evaluate [TASK ...]``: one row per shipped policy.
* ``promp-gym plot TASK --out FILE.png``: Fig. 2.2-style distributions (Hockey-v0: Fig. 2.12,
  the pucks' resting positions under the distance, angle, union, product and conditioned ProMPs).
* ``promp-gym render TASK --out FILE.png``: the last frame of one episode of the shipped policy
  (``--policy FILE`` for another; tasks without a shipped policy, Hockey-v0: of the demonstrator).

This module parses and checks the command line; the ``fit`` and ``train`` pipelines it runs are
:func:`promp_gym.pipelines.fit_task` and :func:`promp_gym.pipelines.train_task`.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import warnings

import numpy as np

import promp_gym  # noqa: F401  (registers the environments)
from .files import atomic_imsave, atomic_write_json, open_npz
from .pipelines import (check_demonstration_files, check_trainable, demonstrator_kwargs_of, fit_command, fit_task,
                        train_budget, train_command, train_task)
from .rl.refine import CheckpointWarning
from .tasks import TASKS

__all__ = ["main"]


def _task(name: str) -> str:
    """The task ID of ``name``: a full ID, ``ViaPoint-v0`` or ``ViaPoint`` (with or without the
    ``promp_gym/`` prefix).  A task's name wins over a file of that name in the working folder."""
    if name in TASKS:
        return name
    short_name = name[len("promp_gym/"):] if name.startswith("promp_gym/") else name
    for env_id in TASKS:  # accept "ViaPoint-v0" and "ViaPoint"
        short = env_id.split("/", 1)[1]
        if short_name in (short, short.rsplit("-", 1)[0]):
            return env_id
    if name.endswith(".npz") or os.path.exists(name):
        raise ValueError(f"{name!r} is a file, not a task; give the task (one of {', '.join(TASKS)}) and the "
                         f"file with --policy (plot, render) or --policies FOLDER (evaluate)")
    base = short_name.rsplit("-v", 1)[0]
    for env_id in TASKS:  # another version of a known task (BoxPushing-v0 became v1)
        if env_id.split("/", 1)[1].rsplit("-v", 1)[0] == base:
            raise ValueError(f"unknown task {name!r}: this promp-gym has {env_id} (its env docstring's "
                             f"version history says what changed)")
    raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(TASKS)}")


def _seed(text: str) -> int:
    """argparse type of ``--seed``: a non-negative integer (gymnasium refuses negative reset seeds)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {value}")
    return value


def _writable(path: str, flag: str = "--out") -> None:
    """Fail now, before any work, if ``path`` cannot be written: its folder, or the nearest folder above
    it that exists (the writers create the rest), must take a new file.  Nothing is created here: a
    command refused by a later check left an empty folder behind."""
    import tempfile

    if os.path.isdir(path) or path.endswith(("/", os.sep)):
        raise ValueError(f"{flag} {path!r} is a folder; give a file name")
    folder = os.path.dirname(os.path.abspath(path))
    existing = folder
    while not os.path.exists(existing):
        existing = os.path.dirname(existing)
    if not os.path.isdir(existing):
        raise ValueError(f"{flag} {path!r} cannot be written: {existing!r} is a file, not a folder")
    try:
        with tempfile.NamedTemporaryFile(dir=existing, prefix=".probe-"):
            pass
    except OSError as exc:
        where = f"its folder {folder!r}" if existing == folder else f"{existing!r}, where its folder {folder!r} goes,"
        raise ValueError(f"{flag} {path!r} cannot be written: {where} cannot hold a new file "
                         f"({exc.strerror or exc})") from None


def _file_format(path: str) -> str | None:
    """The ``format`` of a promp-gym npz file at ``path`` (policy, demonstrations or a training
    checkpoint), None for anything else (no file, another kind of file, unreadable)."""
    try:
        with open_npz(path) as f:
            # policies and demonstrations keep it in "metadata", checkpoints in "state" (they were "not ours")
            entry = "metadata" if "metadata" in f.files else "state" if "state" in f.files else None
            return json.loads(str(f[entry])).get("format") if entry else None
    except Exception:   # noqa: BLE001  (any unreadable file is "not ours")
        return None


def _not_another_kind(path: str, keeps: str, flag: str = "--out") -> None:
    """Refuse to write a file of kind ``keeps`` over a promp-gym file of the other kind (a policy
    over demonstrations or the reverse): that is a slip, not a replacement."""
    found = _file_format(path) if os.path.isfile(path) else None
    if found is not None and found != keeps:
        raise ValueError(f"{flag} {path} is a {found.replace('promp-gym-', '')} file; writing "
                         f"{keeps.replace('promp-gym-', '')} over it would destroy it: choose another path")


def _replacing_another_policy(path: str, given: bool, command: str) -> None:
    """Refuse to replace, at the *default* ``--out`` (``policies/``), a policy file that another
    command wrote: ``promp-gym fit TASK`` / ``train TASK`` regenerate the shipped files, but a
    run with other settings would silently put its policy where ``evaluate`` reads the shipped
    one.  An explicit ``--out`` (also the same path) is the user's choice."""
    if given or not os.path.isfile(path):
        return
    from .policy import ProMPPolicy

    try:
        recorded = (ProMPPolicy.read_metadata(path).get("training") or {}).get("command")
    except (ValueError, OSError):   # not a readable policy file: nothing of the user's is replaced
        return
    if recorded != command:
        raise ValueError(f"{path} holds the policy written by {recorded!r}; this run ({command}) would replace it "
                         f"with another: pass --out FILE (--out {path} replaces it on purpose)")


def _writes(fmt: str, kind: str) -> bool:
    """Whether matplotlib writes ``fmt`` here: a tiny figure (``kind="figure"``, ``savefig``) or a tiny
    image (``"image"``, ``imsave``, which hands raster formats to Pillow) written to memory.  Probed,
    not listed: pgf needs a LaTeX installation, and Pillow knows fewer names than matplotlib lists
    (raw, rgba, svgz, tif)."""
    import io

    from matplotlib.figure import Figure
    from matplotlib.image import imsave

    try:
        if kind == "figure":
            fig = Figure(figsize=(0.5, 0.5))
            fig.text(0.5, 0.5, "x")           # (text makes pgf call LaTeX, as the real figure's labels do)
            fig.savefig(io.BytesIO(), format=fmt)
        else:
            imsave(io.BytesIO(), np.zeros((2, 2, 3), dtype=np.uint8), format=fmt)
    except Exception:   # noqa: BLE001  (any failure: the format is not writable here)
        return False
    return True


def _image_out(path: str, flag: str = "--out", kind: str = "figure") -> None:
    """``path`` must name an image format matplotlib writes here (by its extension; ``kind`` as in
    :func:`_writes`) and be writable."""
    from matplotlib.figure import Figure

    formats = Figure().canvas.get_supported_filetypes()
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    if ext not in formats or not _writes(ext, kind):
        usable = sorted(f for f in formats if _writes(f, kind))
        raise ValueError(f"{flag} {path!r}: the extension must be an image format this machine writes, one of "
                         f"{', '.join(usable)}; got {('.' + ext) if ext else 'none'}")
    _writable(path, flag)


def _policy_path(env_id: str, folder: str = "policies") -> str:
    return os.path.join(folder, env_id.split("/", 1)[1] + ".npz")


def _policy_to_show(env_id: str, given: str | None) -> str:
    """The policy file ``plot``/``render`` read: ``given`` (``--policy``) or the shipped one, which must exist here."""
    from .evaluation import default_policies_dir

    if given is not None:
        return given
    name = os.path.basename(_policy_path(env_id))
    path = os.path.join(default_policies_dir(name), name)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no shipped policy {path!r} here or in the source checkout (run from the repository "
                                f"root or pass --policy)")
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="promp-gym", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="cmd", required=True)

    p = sub.add_parser("demos", help="record demonstrations of a task")
    p.add_argument("task")
    p.add_argument("--n", type=int, help="episodes (default 200; not with --set, whose sets have their own size)")
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--set", help="one of the task's named demonstration sets (TASKS[task]['demonstration_sets']): "
                                 "its env and demonstrator arguments, and with --seed S the seeds fit uses for it "
                                 "(S + 1000 k for the k-th set)")
    p.add_argument("--out", required=True)

    p = sub.add_parser("fit", help="fit the task's ProMP policy and save it under policies/")
    p.add_argument("task")
    p.add_argument("--demos", action="append",
                   help="a demonstration file (default: record the task's sets); repeat it for a mixture, "
                        "one file per primitive in the order of the task's fit settings")
    p.add_argument("--out", help="policy file (default policies/<Task>-vN.npz)")
    p.add_argument("--seed", type=_seed)
    p.add_argument("--n-demos", type=int)
    p.add_argument("--n-basis", type=int)
    p.add_argument("--width-factor", type=float)
    p.add_argument("--regularization", choices=["ridge", "jerk"])
    p.add_argument("--alpha", type=float,
                   help="prior variance alpha*I of the weights, for a fit from a single demonstration (thesis "
                        "footnote 2; model-based tasks)")
    p.add_argument("--eval-episodes", type=int, default=100)

    p = sub.add_parser("train", help="imitation, then RL refinement in weight space; saves the refined policy")
    p.add_argument("task")
    p.add_argument("--algo", choices=["power", "reps", "cmaes", "ppo", "contextual_reps"],
                   help="default: the task's (contextual_reps for the goal-conditioned Hockey-v0)")
    p.add_argument("--episodes", type=int, help="training episodes (default: the task's; 1000 for the via-point tasks, "
                                                          "2000 for Hockey-v0)")
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--n-envs", type=int, default=1, help="worker processes for the rollouts")
    p.add_argument("--out", help="policy file (default policies/<Task>-vN.refined.npz)")
    p.add_argument("--out-dir", help="checkpoints and learning curve (default runs/<Task>-<algo>-<seed>)")
    p.add_argument("--resume", action="store_true", help="continue from the checkpoint in --out-dir")
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", help="also write the two evaluation rows and the refinement's provenance as JSON")

    p = sub.add_parser("evaluate", help="success rate of every shipped policy")
    p.add_argument("tasks", nargs="*")
    p.add_argument("--policies", help="folder of policy files (default: policies/ here, else the source checkout's)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--json", help="also write the rows as JSON")

    p = sub.add_parser("plot", help="Fig. 2.2-style figure of demonstrations and reproductions")
    p.add_argument("task")
    p.add_argument("--out", required=True)
    p.add_argument("--policy", help="policy file (default: the shipped one)")
    p.add_argument("--n", type=int, default=None,
                   help="episodes of each distribution (default 200; Hockey-v0: executions of each primitive, default 50)")
    p.add_argument("--seed", type=_seed, default=0)

    p = sub.add_parser("render", help="save the last frame of one episode of the shipped policy "
                                      "(tasks without one: of the task's demonstrator)")
    p.add_argument("task")
    p.add_argument("--out", required=True)
    p.add_argument("--policy")
    p.add_argument("--seed", type=_seed, default=0)

    args = parser.parse_args(argv)
    try:
        return _run(args)
    except BrokenPipeError:
        # the reader of stdout went away (`promp-gym evaluate | head`): stop quietly, as a pipeline
        # expects; stdout goes to /dev/null so that Python's exit does not complain about it either
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):   # (a stdout without a file descriptor)
            pass
        return 1
    except (ValueError, TypeError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        run_dir = getattr(args, "run_dir", None)
        if args.cmd == "train" and run_dir and os.path.exists(os.path.join(run_dir, "checkpoint.npz")):
            hint = " (the last checkpoint is intact: the same command with --resume continues the run)"
        elif args.cmd == "train":
            hint = " (before the first checkpoint: nothing to resume)"
        else:
            hint = ""
        print(f"interrupted{hint}", file=sys.stderr)
        return 130


def _run(args) -> int:
    from .demonstrations import collect_demonstrations
    from .evaluation import default_policies_dir, evaluate_shipped, format_table
    from .policy import ProMPPolicy

    if args.cmd == "demos":
        env_id = _task(args.task)
        _writable(args.out)
        _not_another_kind(args.out, "promp-gym-demonstrations")
        if args.n is not None and args.n < 1:   # (the message named the Python argument n)
            raise ValueError(f"--n must be a positive integer, got {args.n}")
        if args.set is not None:
            from .demonstrations import collect_demonstration_sets

            if args.n is not None:
                raise ValueError(f"--n: a named set has its own size (TASKS[{env_id!r}]['demonstration_sets'])")
            known = list(TASKS[env_id].get("demonstration_sets") or {})
            if args.set not in known:
                raise ValueError(f"--set {args.set!r}: {env_id} has the demonstration sets {known}" if known else
                                 f"--set {args.set!r}: {env_id} has no named demonstration sets")
            demos = collect_demonstration_sets(env_id, [args.set], seed=args.seed)[args.set]
        else:
            demos = collect_demonstrations(env_id, n=200 if args.n is None else args.n, seed=args.seed)
        demos.save(args.out)
        print(f"{len(demos)} demonstrations of {env_id} (seed {demos.metadata.get('seed', args.seed)}"
              f"{', set ' + args.set if args.set else ''}, demonstrator success "
              f"{100 * demos.success_rate():.1f}%) -> {args.out}")
        return 0
    if args.cmd == "fit":
        env_id = _task(args.task)
        if args.eval_episodes < 1:   # before the demonstrations are recorded
            raise ValueError(f"--eval-episodes must be a positive integer, got {args.eval_episodes}")
        out = args.out or _policy_path(env_id)
        _writable(out)
        if any(os.path.abspath(out) == os.path.abspath(d) for d in args.demos or []):
            raise ValueError(f"--out {out} is one of the --demos files; writing the policy over it would destroy the "
                             "demonstrations: choose another path")
        _not_another_kind(out, "promp-gym-policy")
        overrides = {"n_basis": args.n_basis, "width_factor": args.width_factor,
                     "regularization": args.regularization, "alpha": args.alpha}
        command = fit_command(env_id, args.demos, args.seed, args.n_demos, args.eval_episodes, overrides)
        _replacing_another_policy(out, args.out is not None, command)
        demos = args.demos
        if demos and TASKS[env_id].get("fit", {}).get("kind") in ("model_free", "mixture"):
            demos = check_demonstration_files(env_id, demos)
        _, row = fit_task(env_id, demos=demos, out=out, eval_episodes=args.eval_episodes, seed=args.seed,
                          n_demos=args.n_demos, command=command, **overrides)
        print(format_table([row]))
        print(f"-> {out}")
        return 0
    if args.cmd == "train":
        env_id = _task(args.task)
        out = args.out or _policy_path(env_id).replace(".npz", ".refined.npz")
        algo = args.algo or TASKS[env_id].get("train", {}).get("algorithm", "power")
        out_dir = args.out_dir or os.path.join("runs", f"{env_id.split('/', 1)[1]}-{algo}-{args.seed}")
        args.run_dir = out_dir   # (for the interrupt message: is there a checkpoint to resume from?)
        check_trainable(env_id, args.algo)    # before any folder is made
        for flag, value in (("--episodes", args.episodes), ("--eval-episodes", args.eval_episodes),
                            ("--n-envs", args.n_envs)):
            if value is not None and value < 1:
                raise ValueError(f"{flag} must be a positive integer, got {value}")
        # the run's own files: a policy or JSON written over one of them would destroy it
        taken = {os.path.abspath(os.path.join(out_dir, f)): "a file of the run in --out-dir"
                 for f in ("checkpoint.npz", "curve.json", "curve.png")}
        for flag, path in (("--out", out), ("--json", args.json)):
            if not path:
                continue
            if os.path.abspath(path) in taken:
                raise ValueError(f"{flag} {path} would overwrite {taken[os.path.abspath(path)]}; choose another path")
            taken[os.path.abspath(path)] = "the policy file (--out)"
        _writable(out)
        _not_another_kind(out, "promp-gym-policy")
        _replacing_another_policy(out, args.out is not None, train_command(
            env_id, *train_budget(TASKS[env_id].get("train", {}), algo, args.episodes), args.seed,
            args.eval_episodes, args.n_envs))
        _writable(os.path.join(out_dir, "curve.json"), "--out-dir")
        if args.json:
            _writable(args.json, "--json")
            _not_another_kind(args.json, "json", "--json")   # (evaluate wrote its rows over the policy it read)
        has_checkpoint = os.path.exists(os.path.join(out_dir, "checkpoint.npz"))
        if args.resume and not has_checkpoint:
            print(f"--resume: no checkpoint in {out_dir}, starting a new run", file=sys.stderr)
        elif has_checkpoint and not args.resume:
            print(f"starting a new run in {out_dir}: its checkpoint and learning curve are replaced "
                  "(--resume continues that run)", file=sys.stderr)
        with warnings.catch_warnings():   # the two lines above say it; refine's warnings would repeat them
            warnings.simplefilter("ignore", CheckpointWarning)
            refined, before, after, result = train_task(
                env_id, algorithm=algo, episodes=args.episodes, seed=args.seed, n_envs=args.n_envs, out=out,
                out_dir=out_dir, resume=args.resume, eval_episodes=args.eval_episodes,
                progress=not args.no_progress)
        before["policy"], after["policy"] = "imitation", f"imitation + {algo}"
        print(format_table([before, after]))
        used, asked = result.provenance["episodes_used"], result.provenance["episodes"]
        rounded = f" ({asked} asked for, rounded up to whole batches of the optimiser)" if used > asked else ""
        print(f"refinement: {used} episodes{rounded}, "
              f"{result.provenance['unstable_rollouts']} unstable; curve in {out_dir}/curve.png")
        if args.json:
            atomic_write_json(args.json, {"command": refined.metadata["training"]["command"], "imitation": before,
                                          "refined": after, "refinement": result.provenance})
        print(f"-> {out}")
        return 0
    if args.cmd == "evaluate":
        tasks = [_task(t) for t in args.tasks] or None
        if args.episodes < 1:
            raise ValueError(f"--episodes must be a positive integer, got {args.episodes}")
        if args.json:
            _writable(args.json, "--json")
            _not_another_kind(args.json, "json", "--json")   # (evaluate wrote its rows over the policy it read)
        unreadable: list = []
        folder = args.policies
        if folder is not None and not os.path.isdir(folder):   # (the message named policies_dir)
            raise ValueError(f"--policies {folder!r} is not a folder of policy files")
        if folder is None:
            folder = default_policies_dir()
            if folder != "policies" and os.path.isdir(folder):
                print(f"(no policies/ here: the shipped policies of {folder})", file=sys.stderr)
        rows = evaluate_shipped(args.policies, tasks, n_episodes=args.episodes, seed=args.seed, errors=unreadable)
        for path, message in unreadable:
            print(f"error: skipped {path}: {message}", file=sys.stderr)
        if not rows:
            print(f"no {'readable ' if unreadable else ''}policies under {folder!r}", file=sys.stderr)
            return 1
        print(format_table(rows))
        if args.json:
            atomic_write_json(args.json, rows)
        return 1 if unreadable else 0
    if args.cmd == "plot":
        from .demonstrations import collect_demonstrations
        from .plotting import plot_distributions, rollout_observations

        env_id = _task(args.task)
        _image_out(args.out)
        if args.n is not None and args.n < 1:
            raise ValueError(f"--n must be a positive integer, got {args.n}")
        if env_id == "promp_gym/Hockey-v0":
            if args.policy is not None:
                raise ValueError("plot Hockey-v0 draws Fig. 2.12 from the five primitives it fits afresh; it takes no "
                                 "--policy (a refined contextual policy: promp-gym evaluate --policies FOLDER, or "
                                 "promp-gym render Hockey-v0 --policy FILE)")
            # Fig. 2.12: the pucks' resting positions under the five primitives (fitted here, no shipped policy)
            from .experiments.hockey import plot_resting_positions, run_experiments

            n = 50 if args.n is None else args.n
            plot_resting_positions(run_experiments(seed=args.seed, episodes=n, conditioned_episodes=n, teacher_episodes=0,
                                                   diagnose=False),
                                   args.out)
            print(f"-> {args.out}")
            return 0
        args.n = 200 if args.n is None else args.n
        policy = ProMPPolicy.load(_policy_to_show(env_id, args.policy), env=env_id)   # refuses another task's file
        # fresh demonstrations (seeds apart from the training ones) of the demonstrator the policy learned from
        demo_kwargs = demonstrator_kwargs_of(policy.metadata)
        demos = collect_demonstrations(env_id, n=args.n, seed=args.seed + 5_000_000, env_kwargs=policy.env_kwargs,
                                       demonstrator_kwargs=demo_kwargs)
        repro_obs = rollout_observations(policy, env_id, args.n, seed=args.seed + 6_000_000,
                                         env_kwargs=policy.env_kwargs)
        import gymnasium as gym
        base = gym.make(env_id, **policy.env_kwargs).unwrapped
        via_t, via_q = getattr(base, "via_times", None), getattr(base, "via_targets", None)
        demo_obs = np.array([ep["observations"] for ep in demos.episodes])
        demo_states, repro = base.state_from_observation(demo_obs), base.state_from_observation(repro_obs)
        task_space = sensors = None
        if hasattr(base, "ee_positions"):
            # the planar arms: a row of end-effector paths (Fig. 3.3, 3.5), task-space via-points on it
            task_space = (base.ee_positions(demo_states), base.ee_positions(repro))
        if getattr(base, "sensor_dim", 0):
            # box pushing's fingertip force (Fig. 3.4)
            sensors = (base.sensor_from_observation(demo_obs), base.sensor_from_observation(repro_obs),
                       getattr(base, "sensor_labels", [f"sensor {j + 1}" for j in range(base.sensor_dim)]))
        title = env_id + (f"  (demonstrator: {', '.join(f'{k}={v}' for k, v in demo_kwargs.items())})"
                          if demo_kwargs else "")
        if policy.env_kwargs:   # both rows run on the policy's task variant (e.g. a refined policy's moved via-point)
            title += f"  (task: {', '.join(f'{k}={v}' for k, v in policy.env_kwargs.items())})"
        plot_distributions(demo_states, repro, base.dt, args.out, via_t, via_q, title=title,
                           units=getattr(base, "state_units", ("rad", "rad/s")), task_space=task_space,
                           sensors=sensors)
        print(f"-> {args.out}")
        return 0
    if args.cmd == "render":
        import gymnasium as gym

        env_id = _task(args.task)
        _image_out(args.out, kind="image")
        if args.policy is None and "fit" not in TASKS[env_id]:
            # no shipped policy (goal-conditioned Hockey-v0): show the task's demonstrator instead
            from .demonstrations import make_demonstrator

            env = gym.make(env_id, render_mode="rgb_array")
            demo, who = make_demonstrator(env_id, env.unwrapped), "the task's demonstrator (no shipped policy)"
            act_of = lambda obs, t, state: (demo.act(obs, t), None)  # noqa: E731
        else:
            path = _policy_to_show(env_id, args.policy)
            policy = ProMPPolicy.load(path, env=env_id, seed=args.seed)   # refuses another task's file
            env = gym.make(env_id, render_mode="rgb_array", **policy.env_kwargs)
            who = path
            act_of = lambda obs, t, state: policy.predict(obs, state=state)  # noqa: E731
        obs, _ = env.reset(seed=args.seed)
        state, done, t = None, False, 0
        while not done:
            act, state = act_of(obs, t, state)
            obs, _, term, trunc, _ = env.step(act)
            done, t = term or trunc, t + 1
        atomic_imsave(args.out, env.render())
        env.close()
        print(f"{env_id}, last frame of one episode of {who} -> {args.out}")
        return 0
    raise AssertionError(args.cmd)


if __name__ == "__main__":
    sys.exit(main())

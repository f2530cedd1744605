"""Test helpers shared by the wrapper tests: a shipped policy on its ``train`` task, and the policy's
own deterministic episode."""


def shipped_on_train_task(env_id):
    """``(shipped policy, the same primitive(s) on TASKS[env_id]["train"]["env_kwargs"])``."""
    from promp_gym.policy import ProMPPolicy
    from promp_gym.tasks import TASKS

    shipped = ProMPPolicy.load(f"policies/{env_id.split('/', 1)[1]}.npz")
    return shipped, ProMPPolicy(shipped.promp, env_id, controller=shipped.controller_name,
                                env_kwargs=TASKS[env_id]["train"]["env_kwargs"], seed=0, **shipped.controller_kwargs)


def own_episode(policy, task, seed):
    """The return and final info of the policy's own deterministic episode on ``task`` reset with ``seed``
    (what the episodic wrapper's step of ``a = 0`` must reproduce)."""
    obs, _ = task.reset(seed=seed)
    state, ret, done = None, 0.0, False
    while not done:
        act, state = policy.predict(obs, state=state, deterministic=True)
        obs, r, term, trunc, last = task.step(act)
        ret += r
        done = term or trunc
    return ret, last

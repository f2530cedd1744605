"""promp_gym/__init__.py: importing the package registers the tasks and picks a headless GL back end."""
import os
import subprocess
import sys

import pytest

CODE = "import os, promp_gym, gymnasium as gym; print(os.environ.get('MUJOCO_GL')); gym.spec('promp_gym/Hockey-v0')"


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    return {**env, **extra}


def _python(code: str, **extra) -> list:
    """The whitespace-split stdout of ``python -c code`` in a fresh process without a display."""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=_env(**extra))
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout.split()


@pytest.mark.parametrize("extra, expected", [({}, "egl"), ({"MUJOCO_GL": "osmesa"}, "osmesa"),
                                             ({"DISPLAY": ":0"}, "None")])
def test_headless_machines_get_egl_unless_the_user_chose(extra, expected):
    """No display and no choice: ``MUJOCO_GL=egl``; a user's choice or a display is left alone."""
    assert _python(CODE, **extra) == [expected]


def test_only_linux_gets_the_default():
    """mujoco accepts MUJOCO_GL=egl on Linux only (elsewhere ``import mujoco`` raises): on another
    system the import leaves MUJOCO_GL unset."""
    code = ("import platform; platform.system = lambda: 'Darwin'; import os, promp_gym; "
            "print(os.environ.get('MUJOCO_GL'))")
    assert _python(code)[-1] == "None"


def test_a_mujoco_task_renders_headless_after_a_plain_import():
    """What the default is for: rgb_array frames of a MuJoCo task with nothing set by the user."""
    code = ("import numpy as np, gymnasium as gym, promp_gym; env = gym.make('promp_gym/Hockey-v0', "
            "render_mode='rgb_array'); env.reset(seed=0); f = env.render(); print(f.shape, float(f.std()) > 1)")
    assert _python(code)[-1] == "True"


def test_the_optimisers_are_part_of_the_rl_namespace():
    """``from promp_gym.rl import PoWER`` (etc.) gives the classes of ``promp_gym.rl.optimizers``."""
    import promp_gym.rl as rl
    from promp_gym.rl import optimizers

    for name in ("Optimizer", "PoWER", "EpisodicREPS", "ContextualREPS", "CMAES"):
        assert name in rl.__all__ and getattr(rl, name) is getattr(optimizers, name)
    opt = rl.PoWER(3, seed=0)
    assert opt.ask(4).shape == (4, 3)

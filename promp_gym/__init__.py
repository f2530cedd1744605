"""promp-gym: Probabilistic Movement Primitives (Paraschos 2017) as Gymnasium tasks.

Importing the package registers every task as ``promp_gym/<Task>-vN`` (``promp_gym.tasks.TASKS``
lists them; a version is bumped when dynamics, reward or success change).

Headless rendering: MuJoCo picks its OpenGL back end from ``MUJOCO_GL`` when it is first
imported.  On a Linux machine without a display (no ``DISPLAY`` or ``WAYLAND_DISPLAY``) and
without a choice of the user's, importing promp_gym first sets ``MUJOCO_GL=egl``, so that
``render_mode="rgb_array"`` and ``promp-gym render`` work there instead of failing with
"an OpenGL platform library has not been loaded".  Only on Linux: mujoco accepts ``egl`` there
alone (on macOS it would refuse to import; its default, CGL, renders without a display).  It has
no effect if mujoco was imported before.
"""
import os as _os
import platform as _platform

if (_platform.system() == "Linux" and "MUJOCO_GL" not in _os.environ
        and not (_os.environ.get("DISPLAY") or _os.environ.get("WAYLAND_DISPLAY"))):
    _os.environ["MUJOCO_GL"] = "egl"

from .core import ProMP, ContextualProMP, blend, GaussianBasis, VonMisesBasis, LinearDynamics  # noqa: E402
from .tasks import register_all as _register_all  # noqa: E402

_register_all()

__version__ = "0.1.0"
__all__ = ["ProMP", "ContextualProMP", "blend", "GaussianBasis", "VonMisesBasis", "LinearDynamics",
           "collect_demonstrations", "DemonstrationSet", "ProMPPolicy", "__version__"]


def __getattr__(name):
    # heavier pieces are imported on first use
    if name in ("collect_demonstrations", "DemonstrationSet"):
        from . import demonstrations
        return getattr(demonstrations, name)
    if name == "ProMPPolicy":
        from .policy import ProMPPolicy
        return ProMPPolicy
    raise AttributeError(f"module 'promp_gym' has no attribute {name!r}")

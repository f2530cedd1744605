"""What every MuJoCo task env of the package shares beyond gymnasium's ``MujocoEnv``.

:class:`CopyableMujocoEnv`: ``copy.deepcopy`` and ``pickle`` of an env that has rendered.
gymnasium's ``MujocoRenderer`` keeps its OpenGL viewers (ctypes pointers) once ``render()`` has run,
and those cannot be copied: ``deepcopy`` of a rendered BoxPushing-v1 or Hockey-v0 raised
``ValueError: ctypes objects containing pointers cannot be pickled`` (gymnasium's own MuJoCo envs
are ``EzPickle``, which re-builds the env from its arguments and so loses the episode's state).
Here the copy keeps everything -- model, data, episode state, random generator -- and gets a
renderer with the same settings whose viewers are not opened yet: its first ``render()`` opens
its own context, the original keeps its viewers.

:meth:`CopyableMujocoEnv.render` also makes the env's own OpenGL context current before it draws.
gymnasium's renderer does so only when it opens a viewer, so with two rendering envs in one
process (an env and its copy, the demonstrator's env beside the policy's) the first env's later
frames were drawn with the second one's context: measured with gymnasium 1.4.0, a BoxPushing-v1
frame after a Hockey-v0 env had rendered came out different from the same state's frame before
(mean pixel 254.9 against 245.5); gymnasium's own InvertedPendulum-v5 beside Reacher-v5 does the
same.
"""
from __future__ import annotations

import copy

__all__ = ["CopyableMujocoEnv"]


class CopyableMujocoEnv:
    """Mixin placed before ``gymnasium.envs.mujoco.MujocoEnv`` in a task env's bases (module docstring)."""

    def __getstate__(self):
        state = self.__dict__.copy()
        renderer = state.get("mujoco_renderer")
        if renderer is not None and (getattr(renderer, "_viewers", None) or getattr(renderer, "viewer", None)):
            fresh = copy.copy(renderer)       # same model, data (shared with the env's state) and settings
            fresh._viewers, fresh.viewer = {}, None
            state["mujoco_renderer"] = fresh
        return state

    def render(self):
        renderer = getattr(self, "mujoco_renderer", None)
        viewer = getattr(renderer, "_viewers", {}).get(getattr(self, "render_mode", None))
        if viewer is not None:
            viewer.make_context_current()     # another env's viewer may have made its own current
        return super().render()

"""Scripted hockey strikes: the stand-in for the thesis' kinesthetic teaching (Sec. 2.5.5).

A human tutor guided the real arm through ten straight shots at varying distances and ten
shots at varying angles with a small spread in distance.  :class:`HockeyDemonstrator` plays
that tutor: it reads the episode's desired goal (angle, distance), plans a strike in joint space
and returns the joint accelerations of the plan (plus a joint-space PD on the plan, so a noisy
start converges to it) -- the env's action.

The strike (all times in s of the 1 s movement, each a parameter of :class:`StrikePlan`)
-------------------------------------------------------------------------------------------
1. approach / backswing, 0 -> 0.35: from the address posture to a backswing posture: the blade
   raised and drawn back against the shooting direction by ``v T_down / 2`` (the distance a
   blade accelerating uniformly from rest to the impact speed ``v`` covers in ``T_down``), the
   shaft tilted back by that distance over the pendulum radius 0.55 m;
2. hit, 0.35 -> 0.55 (``T_down`` = 0.2 s): to the impact posture (blade face on the puck's back,
   normal along the shooting angle, shaft vertical) arriving with the joint velocity
   ``J^+ [v n; -v/0.55 a]`` (blade moving at ``v`` along the face normal ``n``, swinging about the
   blade's width axis ``a``; the minimum-norm joint velocity of the 7-DoF arm);
3. follow-through, 0.55 -> 0.8: to rest at a posture ``v T_follow / 2`` further along ``n`` and
   12 cm up, the shaft tilted forward; then hold.

Each segment is a quintic in joint space matching position, velocity and (zero) acceleration at
both ends, so the plan is C2; the postures come from inverse kinematics of the blade
(:func:`~promp_gym.tasks.hockey.scene.blade_ik`) with a null-space pull towards one preferred
posture, so the joint paths vary smoothly with the goal (what a ProMP needs).

Aiming.  The tutor knows the task: the impact speed for a distance comes from the calibration
table :data:`SPEED_TABLE` (blade speed -> resting distance of straight shots, measured in this env
with this demonstrator without noise; regenerate with :func:`calibrate`), and the aim angle is the
desired angle corrected by the measured angle bias of :data:`ANGLE_TABLE`.

Noise (a human's imprecision; stated defaults, all parameters): the aim angle ``angle_noise_std``
= 1.0 degree, the relative impact speed ``speed_noise_std`` = 2 %, the postures
``posture_noise_std`` = 0.005 rad per joint of the backswing and follow-through postures and of the
impact posture's null space (the contact is very sensitive to the blade's pose at impact, so the noise
is kept out of the pose that touches the puck).  Measured, 100 straight shots at (0 degrees, 1.5 m)
per source, the env's reset noise off (``OMP_NUM_THREADS=1 python scripts/diagnose_hockey_noise.py
--json scripts/results/diag_hockey_noise.json``, 2 min): the aim noise alone spreads the resting
angle 1.08 degrees, the speed noise alone the distance 0.052 m, the posture noise alone 0.01 degrees
and 0.001 m; all three 1.08 degrees and 0.052 m.  Drawn per episode from the env's
``np_random`` at ``act(obs, 0)`` (episode ``i`` of :func:`promp_gym.collect_demonstrations`
depends only on its reset seed) or from the demonstrator's own ``seed``.
"""
from __future__ import annotations

import numpy as np

from ...core.checks import positive
from ...robots import panda
from . import scene

__all__ = ["HockeyDemonstrator", "StrikePlan", "make_demonstrator", "calibrate", "SPEED_TABLE", "ANGLE_TABLE",
           "IMPACT_TIME"]

N = panda.N_DOF
PIVOT_RADIUS = 0.55
#: default durations (s) of the strike's approach and hit segments (:class:`StrikePlan`)
T_BACK, T_DOWN = 0.35, 0.2
#: the planned impact instant (s): the blade's face is on the puck's back, moving at the impact speed
IMPACT_TIME = T_BACK + T_DOWN

#: calibration (blade speed at impact in m/s, resting distance in m) of straight shots without noise,
#: from :func:`calibrate` (see its docstring for the command).
SPEED_TABLE = ((1.0, 0.5152), (1.25, 0.7521), (1.5, 1.0167), (1.75, 1.3103), (2.0, 1.6263), (2.25, 1.9608),
               (2.5, 2.2986), (2.75, 2.6623), (3.0, 3.0367))
#: calibration (blade aim angle in degrees, resting angle in degrees) at 1.5 m, without noise.
ANGLE_TABLE = ((-30.0, -30.118), (-20.0, -20.087), (-10.0, -10.038), (0.0, 0.018), (10.0, 10.07),
               (20.0, 20.107), (30.0, 30.122))


def _quintic(t, t0, t1, p0, v0, p1, v1):
    """Position, velocity and acceleration of the quintic with zero end accelerations (vectorised in dims)."""
    h = t1 - t0
    s = np.clip((t - t0) / h, 0.0, 1.0)
    # Hermite basis of a quintic with a0 = a1 = 0
    h00 = 1 - 10 * s ** 3 + 15 * s ** 4 - 6 * s ** 5
    h10 = s - 6 * s ** 3 + 8 * s ** 4 - 3 * s ** 5
    h01 = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5
    h11 = -4 * s ** 3 + 7 * s ** 4 - 3 * s ** 5
    d00 = -30 * s ** 2 + 60 * s ** 3 - 30 * s ** 4
    d10 = 1 - 18 * s ** 2 + 32 * s ** 3 - 15 * s ** 4
    d01 = -d00
    d11 = -12 * s ** 2 + 28 * s ** 3 - 15 * s ** 4
    a00 = -60 * s + 180 * s ** 2 - 120 * s ** 3
    a10 = -36 * s + 96 * s ** 2 - 60 * s ** 3
    a01 = -a00
    a11 = -24 * s + 84 * s ** 2 - 60 * s ** 3
    q = h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1
    qd = (d00 * p0 + d10 * h * v0 + d01 * p1 + d11 * h * v1) / h
    qdd = (a00 * p0 + a10 * h * v0 + a01 * p1 + a11 * h * v1) / h ** 2
    return q, qd, qdd


class StrikePlan:
    """The joint-space strike for one shot (module docstring).

    :param model: the env's model (blade site, arm joints first).
    :param q_start: the start posture (7,).
    :param aim_deg: blade face normal / swing direction in degrees.
    :param speed: blade speed at impact in m/s.
    :param puck_position: (x, y) of the puck.
    :param posture_noise: (3, 7) offsets added to the backswing, impact and follow-through postures.
    """

    def __init__(self, model, q_start, aim_deg: float, speed: float, puck_position=scene.PUCK_START,
                 t_back: float = T_BACK, t_down: float = T_DOWN, t_follow: float = 0.25, posture_noise=None):
        self.times = (0.0, t_back, t_back + t_down, t_back + t_down + t_follow)
        a = np.radians(aim_deg)
        n = np.array([np.cos(a), np.sin(a), 0.0])
        width_axis = np.array([np.sin(a), -np.cos(a), 0.0])
        impact = np.array([puck_position[0], puck_position[1], scene.blade_height()])
        impact[:2] -= (scene.PUCK_RADIUS + scene.BLADE_HALF[0]) * n[:2]
        back = speed * t_down / 2
        follow = speed * t_follow / 2
        noise = np.zeros((3, N)) if posture_noise is None else np.asarray(posture_noise, dtype=float)
        q_imp = scene.blade_ik(model, impact, scene.blade_rotation(aim_deg), scene.PREFERRED_POSTURE)
        jac = scene.blade_jacobian(model, q_imp)
        # the impact posture varies only in the arm's null space: the blade's pose at impact (which
        # the contact is very sensitive to) stays where the aim puts it, to first order
        null = np.eye(N) - np.linalg.pinv(jac) @ jac
        q_imp = q_imp + null @ noise[1]
        q_back = scene.blade_ik(model, impact - back * n + [0, 0, 0.06], scene.blade_rotation(aim_deg, back / PIVOT_RADIUS),
                                q_imp) + noise[0]
        q_fol = scene.blade_ik(model, impact + follow * n + [0, 0, 0.12],
                               scene.blade_rotation(aim_deg, -follow / PIVOT_RADIUS), q_imp) + noise[2]
        jac = scene.blade_jacobian(model, q_imp)
        # swing: blade along +n while the shaft's tilt goes from back (+) to forward (-) about the width axis
        twist = np.concatenate([speed * n, (speed / PIVOT_RADIUS) * width_axis])
        qd_imp = np.linalg.lstsq(jac, twist, rcond=None)[0]
        z = np.zeros(N)
        self.knots = [(np.asarray(q_start, dtype=float), z), (q_back, z), (q_imp, qd_imp), (q_fol, z)]

    def __call__(self, t):
        """``(q, qd, qdd)`` of the plan at time ``t`` (s); holds the last posture after the strike."""
        for k in range(3):
            if t < self.times[k + 1] or k == 2:
                (p0, v0), (p1, v1) = self.knots[k], self.knots[k + 1]
                if t >= self.times[3]:
                    return p1.copy(), np.zeros(N), np.zeros(N)
                return _quintic(t, self.times[k], self.times[k + 1], p0, v0, p1, v1)


def _interp_inverse(table, value):
    """Input of a monotone (input, output) table giving ``value`` (linear, extrapolated at the ends)."""
    x, y = np.array(table, dtype=float).T
    if value <= y[0]:
        i = 0
    elif value >= y[-1]:
        i = len(y) - 2
    else:
        i = int(np.searchsorted(y, value)) - 1
    return float(x[i] + (value - y[i]) * (x[i + 1] - x[i]) / (y[i + 1] - y[i]))


class HockeyDemonstrator:
    """Aims scripted strikes at the desired goal with a human's noise (module docstring).

    :param env: the (unwrapped) :class:`~promp_gym.tasks.hockey.env.HockeyEnv`.
    :param angle_noise_std: aim noise in degrees.
    :param speed_noise_std: relative impact-speed noise.
    :param posture_noise_std: joint noise of the key postures in rad.
    :param kp, kd: PD gains (s^-2, s^-1) on the plan, added to its acceleration.
    :param seed: own seed; default None draws each episode's noise from ``env.np_random``.
    """

    def __init__(self, env, angle_noise_std: float = 1.0, speed_noise_std: float = 0.02,
                 posture_noise_std: float = 0.005, kp: float = 100.0, kd: float = 20.0, seed: int | None = None):
        from .env import HockeyEnv

        if not isinstance(env, HockeyEnv):
            raise TypeError(f"env must be an (unwrapped) HockeyEnv, got {type(env).__name__}")
        for name, val in (("angle_noise_std", angle_noise_std), ("speed_noise_std", speed_noise_std),
                          ("posture_noise_std", posture_noise_std), ("kp", kp), ("kd", kd)):
            positive(name, val, allow_zero=True)
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed must be None or a non-negative integer, got {seed!r}")
        self.env = env
        self.angle_noise_std = float(angle_noise_std)
        self.speed_noise_std = float(speed_noise_std)
        self.posture_noise_std = float(posture_noise_std)
        self.kp, self.kd = float(kp), float(kd)
        self._own = None if seed is None else np.random.default_rng(seed)
        self.plan = None

    def aim(self, goal) -> tuple:
        """Noise-free blade aim angle (degrees) and impact speed (m/s) for a goal (angle, distance)."""
        angle, distance = float(goal[0]), float(goal[1])
        return _interp_inverse(ANGLE_TABLE, angle), _interp_inverse(SPEED_TABLE, distance)

    def start_episode(self, obs) -> None:
        source = self._own if self._own is not None else self.env.np_random
        rng = np.random.default_rng(int(source.integers(2 ** 63 - 1)))
        aim, speed = self.aim(obs["desired_goal"])
        aim += rng.normal(0.0, self.angle_noise_std)
        speed *= float(np.exp(rng.normal(0.0, self.speed_noise_std)))
        noise = rng.normal(0.0, self.posture_noise_std, (3, N))
        self.plan = StrikePlan(self.env.model, self.env.init_qpos[:N], aim, speed,
                               puck_position=self.env.puck_position, posture_noise=noise)
        self.aim_angle, self.speed = aim, speed

    def act(self, obs, t: int) -> np.ndarray:
        """Joint accelerations (the env's action) at step ``t``; ``t = 0`` plans a new shot."""
        if int(t) == 0 or self.plan is None:
            self.start_episode(obs)
        return self.command(obs, t)

    def command(self, obs, t: int) -> np.ndarray:
        """The current plan's acceleration plus the PD on it, at step ``t``."""
        y = self.env.state_from_observation(obs)
        q, qd, qdd = self.plan(int(t) * self.env.dt)
        return qdd + self.kp * (q - y[:N]) + self.kd * (qd - y[N:])


def make_demonstrator(env, **kwargs) -> HockeyDemonstrator:
    """The task's demonstrator (``TASKS["promp_gym/Hockey-v0"]["demonstrator"]``)."""
    return HockeyDemonstrator(env, **kwargs)


def calibrate(speeds=(1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0), angles=(-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0),
              angle_speed: float | None = None,
              env_kwargs=None) -> dict:
    """Measure the noise-free demonstrator's tables (:data:`SPEED_TABLE`, :data:`ANGLE_TABLE`).

    Straight shots at each blade speed (resting distance) and, at the speed for 1.5 m, shots at
    each blade angle (resting angle).  Reproduce the shipped tables with
    ``python -c "from promp_gym.tasks.hockey.demonstrator import calibrate; print(calibrate())"``.
    """
    from .env import HockeyEnv

    env = HockeyEnv(reset_noise_scale=0.0, **(env_kwargs or {}))
    demo = HockeyDemonstrator(env, angle_noise_std=0.0, speed_noise_std=0.0, posture_noise_std=0.0, seed=0)

    def shoot(aim, speed):
        obs, _ = env.reset(seed=0, options={"goal": (0.0, 1.0)})
        demo.plan = StrikePlan(env.model, env.init_qpos[:N], aim, speed, puck_position=env.puck_position)
        for t in range(env.horizon):
            obs, _, term, _, info = env.step(demo.command(obs, t))
        return info

    speed_rows, angle_rows = [], []
    for v in speeds:
        info = shoot(0.0, v)
        speed_rows.append((float(v), round(info["rest_distance"], 4)))
    v15 = _interp_inverse(speed_rows, 1.5) if angle_speed is None else angle_speed
    for a in angles:
        info = shoot(a, v15)
        angle_rows.append((float(a), round(info["rest_angle"], 3)))
    env.close()
    return {"SPEED_TABLE": tuple(speed_rows), "ANGLE_TABLE": tuple(angle_rows)}

"""Quad-link arm tasks of thesis Ch. 3.

Box pushing (Sec. 3.4.2-3.4.3, ``BoxPushing-v1``) and the non-linear via-point task
(Sec. 3.4.4, ``QuadLinkViaPoint-v1``), sharing :mod:`promp_gym.robots.planar_arm`.
"""
from .demonstrator import (BoxPushingDemonstrator, QuadLinkViaPointDemonstrator, make_demonstrator,
                           make_via_point_demonstrator, minimum_jerk_through)
from .env import BOX_TARGET, DEMO_BOX_POSITIONS, HEAVY_BOX_MASS, BoxPushingEnv, ee_reference
from .via_point_env import QUAD_LINK_VIA_POINTS, QuadLinkViaPointEnv

__all__ = ["BoxPushingEnv", "QuadLinkViaPointEnv", "BoxPushingDemonstrator", "QuadLinkViaPointDemonstrator",
           "make_demonstrator", "make_via_point_demonstrator", "minimum_jerk_through", "ee_reference",
           "HEAVY_BOX_MASS", "BOX_TARGET", "DEMO_BOX_POSITIONS", "QUAD_LINK_VIA_POINTS"]

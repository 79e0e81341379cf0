"""The PyBullet world of the conveyor task (headless, DIRECT mode).

Public face: :class:`bullet_sim.conveyor_world.BulletConveyor`, a
:class:`tasks.base.Task`. The pieces (client facade, arm, camera, belt tracker,
sweep planning, cube bookkeeping) are in their own modules. This package never
imports ``decision`` or ``rospy``.
"""

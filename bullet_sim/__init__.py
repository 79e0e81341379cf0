"""The PyBullet world of the conveyor task (headless, DIRECT mode).

Public face: :class:`bullet_sim.conveyor_world.BulletConveyor`, a
:class:`tasks.base.Task` (the contract only). The pieces (client facade, scene, clock,
contacts, replay, joint sampling, arm, camera, belt tracker and detection labels, sweep
planning, cube bookkeeping) are in their own modules. This package never imports
``decision`` or ``rospy``.
"""

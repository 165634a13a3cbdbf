"""The kinematics kernel shared by the human solver and the robot retargeting.

- :mod:`.so3`: rotations (exponential / logarithm, quaternions, Euler angles, slerp);
- :mod:`.dls`: the weighted damped least-squares step (Eq. 4.2-4.3);
- :mod:`.limits`: joint-limit avoidance (Eq. 4.6-4.7) and the joint and velocity guarantees;
- :mod:`.collision`: self-collision avoidance in the velocity step (App. A).

Nothing here knows the human model or a robot: the solvers in
:mod:`depth_mocap.core.human.clik` and :mod:`depth_mocap.core.robot.retarget` assemble their
tasks and call these pieces.
"""

"""The control layer: kinematics, differential IK, the opening schedule, priors and the opening controller.

The controller sees the robot only through :class:`screwgraph.robot_interface.RobotInterface` (encoders in,
impedance set points out) and the robot's *description* (:mod:`screwgraph.robots.iiwa14`), which it compiles
into a robot-only MuJoCo model used purely as a kinematics library. Nothing here imports the simulator
(:mod:`screwgraph.world`), so the same code could drive a real iiwa.

Modules:
    robot_kinematics   forward kinematics of the TCP from measured joint angles (``T_world_grasp``)
    differential_ik    one QP step of differential IK (mink + daqp) with position and velocity bounds
    opening_schedule   the paper's ``theta_{t+1} = theta_t + g_v dt`` schedule, anchored to the progress
    prior_source       starting guesses of the twist: none, truth, wrong, noisy
    opening_config     the controller's settings and joint impedances
    grasp_motions      grasp planning, the approach / insert / close-gripper phases and their motions
    base_placement     where a mobile base stands: the grasp and the predicted opening paths inside the workspace
    estimate_supervisor forces an estimator re-solve when the estimate keeps missing the measured path
    exploration        compliant probing for a free direction when the guess moves nothing
    twist_choice       the twist the opening follows (the estimate oriented to open, or the fallback guess)
    stall_watch        when the opening stops gaining ground: explore, give up, end stop or closed
    cpu_stopwatch      CPU seconds spent inside chosen blocks (the estimator's calls)
    compliant_opening  the ``open`` phase: follow the latest estimate compliantly, feed the estimator, explore
    opening_controller the phase machine: approach, insert, close the gripper, open at 100 Hz, done or failed
"""

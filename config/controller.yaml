# controller_node parameters (ros2 run dhc_ros controller_node --ros-args --params-file config/controller.yaml)
# Defaults are the paper's scenario (Section IV): wall x + y - 10 = 0 seen from the goal [2, 2, 0].
# Sign convention: t is the goal camera's origin in the current camera frame, and the law uses the
# corrected Eq. (8) (dt1/dt = +vy, dt3/dt = -vx), so Theorem 1's signs hold as printed: c1 < 0, c2 < 0.
# `/**` applies the file to the node whatever its namespace or name (-r __ns:=/robot1,
# -r __node:=front_tracker). A node ignores the parameters it does not declare, and a name that
# two nodes declare means the same in both, so the files can also be given together.
/**:
  ros__parameters:
    c1: -0.5                # translation gain (1/s), must be < 0
    c2: -0.5                # rotation gain (1/s), must be < 0
    # Plane normal in the goal camera's LEVEL optical frame (x right, y down, z forward, with
    # camera_mount's roll and pitch taken out), pointing from the camera toward the plane; n3 > 0
    # (the goal camera sees the plane). Need not be unit length. docs/camera-mount.md: an example.
    n: [-0.7071067811865476, 0.0, 0.7071067811865476]
    d: 4.242640687119285    # goal camera's optical centre -> plane (m); 1.0 when unknown (up to scale)
    # The camera body frame in base_link: [x, y, z, roll, pitch, yaw] (m, rad), as
    # static_transform_publisher takes it (the same on tracker_node and sim_node). Its yaw and
    # lever arm map the law's camera twist to the base twist, before saturation.
    camera_mount: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    alpha_mode: zero        # alpha_s in Eq. (10): zero (the paper's choice) or estimated (from H and n)
    policy: auto            # auto (III/IV family, Theorem 1), fused (mean of usable), or I, II, III, IV
    min_denominator: 0.05   # a solution whose Eq. (10) denominators fall below this (in |n|) is not used
    vx_max: 0.5             # saturation, forward (m/s)
    vy_max: 0.5             # saturation, lateral (m/s)
    wz_max: 0.5             # saturation, yaw rate (rad/s)
    keep_direction: false   # true: scale vx, vy together so the translation keeps its direction
    # How the command closes in on the goal (docs/convergence.md). p: the paper's P law, whose
    # convergence is asymptotic (the last 20 cm take about 5 s). scheduled: the same direct law
    # (entries of H, Theorem 1's signs, the saturation, alpha_s) with its gain raised to
    # convergence_gain_far outside convergence_vicinity and convergence_gain_near inside it: about
    # 0.66 x P's time to goal_reached, with 8-13 x P's command noise at the goal (about a third of
    # that of P at gain 20). convergence_* are read by scheduled only.
    convergence_law: p
    convergence_gain_far: 10.0    # 1/s; <= 1 / control period; 1.5 to 2 on a base with lag (10 rings there)
    convergence_gain_near: 2.0    # 1/s inside the vicinity; 0: the P law's own gains there (P's noise, slower)
    convergence_vicinity: 0.008   # in ||H - I||_F, above goal_tolerance: where gain_near takes over
    convergence_same_path: false  # true: the P law's own path, only faster (slower than false)
    # Image-space goal test. Near the goal ||H - I||_F ~ |position error| / d + sqrt(2) |yaw error|:
    # 0.005 at d = 4.24 m is about 2 cm, inside the paper's l_e = 0.05 on (x, y, psi).
    goal_tolerance: 0.005   # ||H - I||_F below this ...
    goal_consecutive: 5     # ... for this many consecutive valid homographies
    stop_at_goal: true      # publish zero while the goal counts as reached
    timeout: 0.5            # s without a valid homography -> ramp to zero velocity
    rate: 20.0              # Hz, watchdog: ramps and zeros at this rate while stopped
    # Acceleration limits [x m/s^2, y m/s^2, yaw rad/s^2], as nav2's velocity_smoother names them:
    # max_accel while a speed grows, max_decel while it shrinks toward zero (positive here; nav2
    # writes max_decel negative). 1e6 is no limit in practice (the paper's ideal base); a real base
    # wants its own figures, e.g. nav2's [2.5, 2.5, 3.2]. Stopping distance: docs/controller.md.
    max_accel: [1000000.0, 1000000.0, 1000000.0]
    max_decel: [1000000.0, 1000000.0, 1000000.0]
    zero_hold: 1.0          # s of zero after a stop, then silence (twist_mux/teleop take over); -1.0: for ever
    start_enabled: true     # false: wait for `ros2 service call /enable std_srvs/srv/SetBool "{data: true}"`
    # Managed (lifecycle) node: true configures and activates at start (runs as a plain node);
    # false: unconfigured until nav2's lifecycle_manager or `ros2 lifecycle set` brings it up.
    # Deactivate ramps to zero within max_decel and holds zero min(zero_hold, 1 s) (1 s with -1.0).
    autostart: true
    input_max_condition: 10000.0  # drop homographies with a larger condition number
    input_max_planar_residual: 0.2  # drop H whose middle row is farther than this from [0, 1, 0]
    use_stamped_cmd_vel: false  # true: geometry_msgs/TwistStamped (as Nav2 in Jazzy)
    cmd_frame_id: base_link     # frame_id of TwistStamped commands
    # Plane normal estimated online (docs/normal-estimation.md): n above is then the initial guess,
    # used until the estimate is trustworthy; d is estimated too when use_odom is true.
    n_source: parameter     # parameter (n, d as set) or estimate
    use_odom: false         # with estimate: subscribe odom (nav_msgs/Odometry) to estimate d
    estimate_max_std_deg: 2.0     # use the estimate once its angular std is below this (deg)
    estimate_min_parallax: 0.05   # ||H^T H - I||_F below this (near the goal): the estimate freezes
    estimate_min_displacement: 0.5  # m of odometry travel before d is estimated
    plane_normal_frame_id: goal_camera_optical_frame  # frame_id of plane_normal (the goal camera's)

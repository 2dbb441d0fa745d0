# controller_node on a real vehicle: the launch default with sim:=false
# (ros2 launch dhc_ros dhc.launch.py sim:=false). Only what differs from the node's defaults
# (config/controller.yaml lists and explains every parameter); set the plane and the base's
# limits to yours before the first run.
/**:
  ros__parameters:
    # Wait for `ros2 service call <ns>/enable std_srvs/srv/SetBool "{data: true}"`: the base does
    # not move when the node starts, only when asked to.
    start_enabled: false
    # The plane: the wall's unit normal in the goal camera's level optical frame, toward the wall
    # (README, "Running the three nodes on a real vehicle"). d: 1.0 when unknown: the law works up
    # to scale (translation gain c1 / d_true), slower, never faster.
    n: [0.0, 0.0, 1.0]
    d: 1.0
    # The base: saturation and acceleration limits [x, y, yaw] it can follow. nav2's
    # velocity_smoother defaults (2.5 m/s^2, 3.2 rad/s^2), with y as x for an omnidirectional base.
    vx_max: 0.3
    vy_max: 0.3
    wz_max: 0.5
    max_accel: [2.5, 2.5, 3.2]
    max_decel: [2.5, 2.5, 3.2]
    # The convergence law stays the paper's P law (convergence_law: p, the default). To arrive
    # sooner, `convergence_law: scheduled` with a gain_far this base can brake from: at most
    # 2 max_decel / max speed, and 1.5 to 2 with 0.1-0.2 s of lag or delay plus the camera's
    # latency (docs/convergence.md, "A real base" and `dhc demo`); the default 10 rings on such a
    # base. The node warns at start when gain_far breaks the braking rule.
    # convergence_law: scheduled
    # convergence_gain_far: 1.5
    # convergence_gain_near: 1.5
    # Jazzy's ros2_controllers bases (mecanum_drive_controller, diff_drive_controller) and nav2
    # take geometry_msgs/TwistStamped.
    use_stamped_cmd_vel: true

# sim_node parameters (ros2 run dhc_ros sim_node --ros-args --params-file config/sim.yaml)
# Defaults are the paper's scenario (Section IV): goal [2, 2, 0], start [-4, -4, pi/4], wall x + y - 10 = 0.
# World = odom frame: x_W, y_W on the ground, z up; a pose is (x, y, psi), psi counter-clockwise from x_W.
# Parameters marked (run time) can be changed with `ros2 param set`; the others are read at start.
# `/**` applies the file to the node whatever its namespace or name (-r __ns:=/robot1,
# -r __node:=front_tracker). A node ignores the parameters it does not declare, and a name that
# two nodes declare means the same in both, so the files can also be given together.
/**:
  ros__parameters:
    physics_rate: 100.0     # Hz, fixed physics step (exact integration of the twist held over each step)
    camera_rate: 30.0       # Hz, camera frames (camera/image_raw + camera/camera_info)
    # Hz, odom messages. The physics runs in fixed 1/physics_rate steps regardless (brought up to date at
    # every command, frame and odom message); 30 Hz instead of 100 saves ~5 % of a core of rclpy overhead.
    odom_rate: 30.0
    cmd_timeout: 0.5        # s (run time): a command older than this stops the vehicle
    use_stamped_cmd_vel: false  # true: cmd_vel is geometry_msgs/TwistStamped (as Nav2 in Jazzy)
    vx_max: 0.5             # m/s (run time), saturation of forward speed
    vy_max: 0.5             # m/s (run time), saturation of lateral speed (left positive)
    wz_max: 0.5             # rad/s (run time), saturation of yaw rate
    start_pose: [-4.0, -4.0, 0.7853981633974483]  # (x, y, psi) (run time): used at start and by `reset`
    goal_pose: [2.0, 2.0, 0.0]       # (x, y, psi): where camera/goal_image is taken
    plane: [1.0, 1.0, -10.0]         # target wall a x + b y + c = 0 (vertical), [a, b, c]
    # centre of the textured rectangle, on the wall (m); z = 0 is the height of base_link's origin
    # (the camera's with camera_mount z = 0)
    wall_center: [6.0, 4.0, 0.0]
    wall_size: [16.0, 12.0]          # width, height of the textured rectangle (m)
    # A photo that scikit-image ships (motorcycle_left: Middlebury 2014 stereo set; astronaut: NASA,
    # public domain; coffee: CC0; chelsea, rocket, immunohistochemistry, hubble_deep_field, ...) or the
    # path of any image file. The texture is printed on the side of the wall that faces the goal.
    texture: motorcycle_left
    # A world of several textured walls instead of the single wall above (plane, wall_center,
    # wall_size and texture are then not used): the path of a world file (YAML; format in
    # docs/simulator.md, "World files") or the name of a shipped one, config/worlds/NAME.yaml:
    # l_route (an L-shaped corridor, 12 m route with a 90 degree turn; try start_pose [0.0, 0.0, 0.0]).
    # '' (the default) is the paper's single wall, its images bit for bit as before.
    world_file: ''
    background: 0           # grey level of everything that is not the wall (0..255)
    # Camera calibration: the colour camera of the TUM RGB-D benchmark, freiburg1 sequences (Sturm et
    # al., IROS 2012): fx 517.3, fy 516.5, cx 318.6, cy 255.3, 640x480. Also tum_freiburg2,
    # tum_freiburg3, or custom (then custom_intrinsics and image_size below are used). No distortion.
    camera: tum_freiburg1
    # Named apart from tracker_node's `intrinsics`: this file's /** section reaches every node.
    custom_intrinsics: [517.3, 516.5, 318.6, 255.3]  # fx, fy, cx, cy (px), only for camera: custom
    image_size: [640, 480]                    # width, height (px), only for camera: custom
    # (run time) mono8 or bgr8, for camera/image_raw and camera/goal_image. mono8 by default: a 640x480
    # bgr8 frame (921 KB) exceeds Fast DDS's default 512 KB shared-memory segment and goes over UDP,
    # where a best-effort subscriber got 21-22 of 30 frames/s (`dhc bench sim`); run sim_node with
    # FASTRTPS_DEFAULT_PROFILES_FILE=config/fastdds_large_images.xml for all 30 (docs/simulator.md).
    encoding: mono8
    noise_std: 0.0          # (run time) Gaussian pixel noise, standard deviation in grey levels; 0 = off
    drop_probability: 0.0   # (run time) probability that a frame is not published; 0 = off
    occlude_target: false   # (run time) true: render the background only (the target is hidden)
    seed: 0                 # seed of the noise and frame-drop generator
    odom_frame: odom                      # frame of odom and goal_pose
    base_frame: base_link                 # child frame of odom (the vehicle, REP-103: x forward, y left)
    camera_frame: camera_optical_frame    # frame_id of images and camera_info (x right, y down, z forward)
    # The base's dynamics (docs/simulator.md, "The base"). The defaults are the ideal base: the
    # velocity is the command, at once. `dhc demo --realistic-base` sets values of a small
    # omnidirectional base (dhc_ros/cli/demo.py, REALISTIC_BASE). A stale command (cmd_timeout) means a
    # zero target, reached through these dynamics, as a base driver's watchdog does.
    actuation_delay: 0.0    # s: a command takes effect this long after it arrives
    velocity_time_constant: [0.0, 0.0, 0.0]  # s (run time), first-order lag [x, y, yaw]; 0 = none
    # m/s^2, m/s^2, rad/s^2 (run time): largest |dv/dt| [x, y, yaw]; 1.0e+6 = unlimited
    max_accel: [1000000.0, 1000000.0, 1000000.0]
    # m/s, m/s, rad/s (run time): random deviation of the velocity on the axes with a non-zero target,
    # correlated over velocity_time_constant; 0 = off
    velocity_noise_std: [0.0, 0.0, 0.0]
    # --- camera realism (docs/simulator.md, "Camera realism"); all off by default ---
    # Camera body frame (REP-103) in base_link: [x, y, z, roll, pitch, yaw] (m, rad), as
    # static_transform_publisher takes it (yaw, then pitch, then roll; positive pitch looks down).
    # Give tracker_node and controller_node the same value (one `/**` file section sets all three).
    camera_mount: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    # Lens distortion rendered and published in camera_info (d; k unchanged; p = [K 0], the
    # rectified image's intrinsics): none, plumb_bob [k1, k2, p1, p2, k3], rational_polynomial
    # [k1, k2, p1, p2, k3, k4, k5, k6] or equidistant [k1, k2, k3, k4] (fisheye)
    distortion_model: none
    distortion: [0.0, 0.0, 0.0, 0.0, 0.0]
    resolution: native        # native (the camera's size), 1280x720 or 1920x1080 (same horizontal field of view)
    blur_sigma: 0.0           # (run time) Gaussian blur, standard deviation in px; 0 = off
    vignetting: 0.0           # (run time) darkening of the farthest corner, fraction; 0 = off
    exposure_gain: 0.0        # (run time) amplitude of the slow gain drift, fraction; 0 = off
    exposure_offset: 0.0      # (run time) amplitude of the slow offset drift, grey levels; 0 = off
    exposure_period: 10.0     # (run time) s, period of the gain drift (the offset's is 1.618 times longer)
    publish_compressed: true  # also camera/image_raw/compressed (encoded only while someone subscribes)
    compressed_codec: jpeg    # (run time) jpeg or png
    jpeg_quality: 95          # (run time) 1..100 (image_transport's default)
    png_level: 3              # (run time) 0..9 (image_transport's default)

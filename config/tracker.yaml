# tracker_node parameters (ros2 run dhc_ros tracker_node --ros-args --params-file config/tracker.yaml)
# Camera images in, the Euclidean homography H (goal -> current, normalized as in README
# "Conventions") out on `homography`; status on `tracker/status`. See docs/tracker.md.
# Every parameter except goal_source, goal_image_file, image_transport and process_width can be
# changed at run time (`ros2 param set`); a change that would refuse the current goal image is
# itself refused.
# `/**` applies the file to the node whatever its namespace or name (-r __ns:=/robot1,
# -r __node:=front_tracker). A node ignores the parameters it does not declare, and a name that
# two nodes declare means the same in both, so the files can also be given together.
/**:
  ros__parameters:
    # Managed (lifecycle) node: true configures and activates at start (runs as a plain node);
    # false: unconfigured until nav2's lifecycle_manager or `ros2 lifecycle set` brings it up.
    # Inactive: no image is processed and no homography published; capture_goal is refused.
    autostart: true
    # --- the goal image ---------------------------------------------------------------
    goal_source: topic        # topic: camera/goal_image (latched; the simulator publishes it)
                              # file: goal_image_file, read at start (the node exits naming the file
                              #       if it is missing, unreadable or has too few features)
                              # capture: only the capture_goal service (which also works with topic and file)
                              # route: the keys of route_folder, one after the other (below)
                              # teach: teach a new route into route_folder while a joystick drives
    goal_image_file: ''       # any image file OpenCV reads, for goal_source: file
    goal_save_file: ''        # a .png: each successful capture_goal saves the goal there (native size)
                              # with its calibration in the .yaml beside it; goal_source: file with
                              # goal_image_file: the same path loads it after a restart ('': not saved)
    capture_timeout: 2.0      # s: capture_goal fails if no camera image arrives within this
    # --- repeating a route (goal_source: route; docs/route.md) ----------------------------
    route_folder: ''          # the route to repeat: a folder with route.yaml
    route_reverse: false      # true: the keys last to first (homing)
    route_autostart: true     # false: wait for the route/start service
    route_switch_tolerance: 0.25  # ||H - I||_F against an intermediate key below which it is passed
    route_switch_distance: 0.5    # m: and d ||H - I||_F below this (d: the key's plane distance)
    route_lost_timeout: 0.5   # s without a valid H against the current key: route state lost
    # --- teaching a route on a robot (goal_source: teach; docs/route.md) --------------------
    teach_key_error: 0.3      # a new key at ||H - I||_F >= this against the last one
    teach_min_inlier_fraction: 0.5  # or when the inliers fall below this fraction
    teach_key_distance: 2.0   # m of odometry, at most, between keys
    teach_key_angle: 0.35     # rad of odometry yaw, at most, between keys
    teach_plane: parameters   # parameters: teach_n, teach_d; estimate: the online estimate where trustworthy
    teach_n: [0.0, 0.0, 1.0]  # the keys' plane normal (level optical frame, toward the plane)
    teach_d: 0.0              # m to that plane: required for teach
    teach_max_odom_age: 0.5   # s: a frame needs an odometry pose this recent
    # --- camera -------------------------------------------------------------------------
    # The lens comes from camera/camera_info (K and D: raw, distorted images are fine;
    # plumb_bob, rational_polynomial and equidistant; any other model is refused in the status
    # and nothing is published). Until a camera_info of the image's size arrives nothing is
    # tracked, unless intrinsics are set here: all zero (as an uncalibrated CameraInfo's K)
    # means none. Setting them is an opt-in, warned at start.
    intrinsics: [0.0, 0.0, 0.0, 0.0]  # fx, fy, cx, cy (px)
    rectified: false          # true for image_proc's image_rect: intrinsics from camera_info's P, D ignored
    # The camera body frame (x forward, y left, z up) in base_link: [x, y, z, roll, pitch, yaw]
    # (m, rad), as static_transform_publisher takes it; positive pitch looks down. The same
    # meaning on tracker_node, controller_node and sim_node (docs/camera-mount.md). The tracker
    # publishes the homography of the level camera (roll and pitch taken out).
    camera_mount: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    # --- images -------------------------------------------------------------------------
    image_transport: raw      # raw: sensor_msgs/Image on camera/image_raw
                              # compressed: sensor_msgs/CompressedImage (JPEG/PNG) on
                              #   camera/image_raw/compressed (image_transport's name, after remapping)
    process_width: 0          # px: downscale wider images to this width (INTER_AREA; K scaled to match),
                              # e.g. 640 for a 1280x720 or 1920x1080 camera; 0: native size
    warn_period: 5.0          # s: throttle of the warnings about dropped images
    status_every_frame: true  # tracker/status for every image; false: 1 Hz and on a change (as /diagnostics)
    debug_max_lines: 80       # most correspondence lines in tracker/debug_image
    # OpenCV worker threads. 1 (default): the figures of `dhc bench tracker` are for one core, and
    # the node leaves the other cores to the simulator and the controller. 0: OpenCV's default
    # (all cores). `dhc bag process` applies it too.
    opencv_threads: 1
    # --- keypoints: find the goal in any view -------------------------------------------
    detector: orb             # orb, sift or akaze (where the OpenCV build has it; slower)
    n_features: 1000          # most keypoints per camera image (where the goal may be small)
    goal_features: 300        # most keypoints of the goal image (matching costs n_features x goal_features)
    matcher: ratio            # ratio: Lowe's ratio test; cross: mutual nearest neighbours
    ratio: 0.8                # ratio test threshold
    min_goal_features: 50     # a goal image with fewer keypoints or corners is refused
    goal_corners: 500         # sub-pixel Shi-Tomasi corners of the goal: the goal points of the tracks
    # --- optical flow ---------------------------------------------------------------------
    lk_window: 11             # px, odd: Lucas-Kanade window
    lk_levels: 3              # pyramid levels above the image
    lk_max_iters: 20          # iterations per level
    lk_epsilon: 0.03          # px: stop criterion
    fb_max_error: 1.0         # px: forward-backward check when anchoring on the goal image (0: off)
    track_fb_check: false     # the same check on the frame-to-frame flow (costs a second flow)
    min_tracks: 40            # fewest tracks worth a tracking step (or an anchoring)
    max_tracks: 120           # most tracks carried frame to frame, spread over the image: bounds the tracking cost
    anchor_corners: 200       # most goal corners sought when anchoring (more: far from the goal many are lost)
    anchor_interval: 20       # re-anchor the tracks on the goal image every this many tracked frames
                              # (0: only after detection and when tracking fails)
    anchor_rms_px: 0.5        # px: re-anchor as soon as a tracked fit's RMS exceeds this (drift)
    # --- robust fit of the pixel homography ---------------------------------------------------
    fit_method: magsac        # magsac (cv2.USAC_MAGSAC, MAGSAC++), ransac (cv2.RANSAC) or usac_fast (cv2.USAC_FAST)
    fit_reproj_threshold: 2.0 # px: inlier threshold
    fit_max_iters: 2000       # bound on the robust iterations (bounded time per frame)
    fit_confidence: 0.999
    fit_refine: false         # least-squares (Levenberg-Marquardt) refit on the inliers (helps ransac
                              # where OpenCV's RANSAC does not refine itself: a no-op on OpenCV 4.6,
                              # Ubuntu Noble; magsac and usac_fast end with their own least squares)
    fit_seed: 0               # cv2.setRNGSeed before every fit: same images, same H
    # --- quality gates: a frame failing one publishes no homography; the status names it ---------
    min_contrast: 8.0         # grey levels: smallest spread (std) of the image (dark or washed-out frames)
    min_match_inliers: 12     # inliers of the coarse keypoint fit (detection path)
    min_inliers: 25           # inliers of the published fit
    min_inlier_ratio: 0.5     # inliers / correspondences of the published fit
    max_rms_px: 1.5           # px: inlier reprojection RMS
    max_condition: 100.0      # condition number sigma1/sigma3 of H
    max_planar_residual: 0.1  # distance of H's middle row from [0, 1, 0] (planar motion, Eq. 7)

# tracker_node on a real vehicle: the launch default with sim:=false. Only what differs from the
# node's defaults (config/tracker.yaml lists and explains every parameter).
/**:
  ros__parameters:
    # The goal is the camera's view where the vehicle was driven to:
    # `ros2 service call <ns>/capture_goal std_srvs/srv/Trigger` takes the next frame. Saved to
    # goal_save_file (with its calibration) if set, for goal_source: file after a restart.
    goal_source: capture
    # A 720p or larger camera: process it at 640 px wide (intrinsics scaled to match).
    process_width: 640
    # tracker/status once a second and on a change, not for every frame: 1.5-3 % of a core
    # less at 30 Hz with a subscriber (docs/performance.md); /diagnostics is unchanged.
    status_every_frame: false

# An L-shaped corridor for route demos (teach and repeat, docs/simulator.md "Worlds").
# Format: docs/simulator.md, "World files". Load it with
#   sim_node --ros-args -p world_file:=l_route -p start_pose:=[0.0,0.0,0.0] \
#       -p goal_pose:=[6.0,6.0,1.5707963267948966]
# World frame = odom: x, y on the ground, z up; z = 0 is base_link's origin (the camera height with
# the default camera_mount), so the walls, 4 m high, stand from z = -1 (floor level) to z = 3.
# The corridor is 4 m wide: leg 1 runs along +x on y = 0 from the start wall (x = -2) to the
# corner at (6, 0); leg 2 runs along +y on x = 6 from the corner to the end wall (y = 8).
# Orientation [roll, pitch, yaw] in radians, R = Rz(yaw) Ry(pitch) Rx(roll): the textured face
# looks along the rectangle's x axis, so [0, 0, yaw] is a vertical wall facing the direction yaw.
version: 1
description: >-
  L-shaped corridor, 4 m wide, 4 m high walls: 6 m along +x, a 90 degree left turn at (6, 0),
  6 m along +y; seven walls, each with its own photo.
rectangles:
  # Leg 1 ends at the wall x = 8, facing back along the corridor (-x): what the camera sees ahead on leg 1.
  - name: corner_far
    position: [8.0, 0.0, 1.0]
    orientation: [0.0, 0.0, 3.141592653589793]
    size: [4.0, 4.0]
    image: motorcycle_left
  # The outer wall of leg 1 (y = -2, on the right when driving along +x), facing +y.
  - name: leg1_right
    position: [3.0, -2.0, 1.0]
    orientation: [0.0, 0.0, 1.5707963267948966]
    size: [10.0, 4.0]
    image: coffee
  # The inner wall of leg 1 (y = 2, on the left), facing -y; it ends at the inner corner (4, 2).
  - name: leg1_left
    position: [1.0, 2.0, 1.0]
    orientation: [0.0, 0.0, -1.5707963267948966]
    size: [6.0, 4.0]
    image: chelsea
  # The outer wall of leg 2 (x = 8, on the right when driving along +y), facing -x; in the plane of
  # corner_far, with another photo.
  - name: leg2_right
    position: [8.0, 5.0, 1.0]
    orientation: [0.0, 0.0, 3.141592653589793]
    size: [6.0, 4.0]
    image: rocket
  # The inner wall of leg 2 (x = 4, on the left), facing +x, from the inner corner (4, 2) on.
  - name: leg2_left
    position: [4.0, 5.0, 1.0]
    orientation: [0.0, 0.0, 0.0]
    size: [6.0, 4.0]
    image: immunohistochemistry
  # The end of the route: the wall y = 8, facing -y: what the camera sees ahead on leg 2.
  - name: route_end
    position: [6.0, 8.0, 1.0]
    orientation: [0.0, 0.0, -1.5707963267948966]
    size: [4.0, 4.0]
    image: astronaut
  # Behind the start (x = -2), facing +x: seen when looking back down leg 1.
  - name: route_start
    position: [-2.0, 0.0, 1.0]
    orientation: [0.0, 0.0, 0.0]
    size: [4.0, 4.0]
    image: camera
# No floor: a textured floor would be a second plane in every view. To add one:
# floor: {image: gravel, z: -1.0, center: [3.0, 3.0], size: [12.0, 12.0]}
# The route (base_link poses x, y, psi): 6 m along leg 1, a 90 degree turn in place at the
# corner, 6 m along leg 2; 12 m in all, the camera looking the way of travel.
route:
  - [0.0, 0.0, 0.0]
  - [6.0, 0.0, 0.0]
  - [6.0, 0.0, 1.5707963267948966]
  - [6.0, 6.0, 1.5707963267948966]

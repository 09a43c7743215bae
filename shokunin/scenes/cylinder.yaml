# The drawing cell with the thesis's cylinder, 100 × 100 × 50 mm, standing.
scene: cylinder
units: mm
robot: {arm: ur3, gripper: {opening: 50}}
objects:
  - {name: table, box: [1200, 1200, 20], pose: {xyz: [0, 0, -10]}}
  - {name: surface, cylinder: {radius: 50, length: 50}, pose: {xyz: [360, 0, 25]}, role: surface}
  - {name: tray_floor, box: [160, 200, 4], pose: {xyz: [200, -250, 2]}}
  - {name: tray_wall_near, box: [160, 4, 20], pose: {xyz: [200, -150, 10]}}
  - {name: tray_wall_far, box: [160, 4, 20], pose: {xyz: [200, -350, 10]}}
  - {name: tray_wall_left, box: [4, 200, 20], pose: {xyz: [120, -250, 10]}}
  - {name: tray_wall_right, box: [4, 200, 20], pose: {xyz: [280, -250, 10]}}
  - {name: tray_rail_near, box: [152, 10, 10], pose: {xyz: [200, -190, 9]}}  # the pens rest on two rails,
  - {name: tray_rail_far, box: [152, 10, 10], pose: {xyz: [200, -310, 9]}}   # so the fingers reach under them
pens:  # lying on the tray's rails along -y; frame: tip at the origin, +z along the body, +x down (a hand at angle 0 comes from above)
  - {name: black, length: 140, radius: 5, tip_length: 15, pose: {xyz: [180, -180, 19], rpy: [90, 90, 0]}}
  - {name: red, length: 140, radius: 5, tip_length: 15, pose: {xyz: [220, -180, 19], rpy: [90, 90, 0]}}
  - {name: blue, length: 140, radius: 5, tip_length: 15, pose: {xyz: [260, -180, 19], rpy: [90, 90, 0]}}
  - {name: green, length: 140, radius: 5, tip_length: 15, pose: {xyz: [140, -180, 19], rpy: [90, 90, 0]}}
camera:  # a structured-light scanner the size of a Photoneo PhoXi M, 700 mm above the table, looking down on the surface and the tray
  width: 1032
  height: 772
  fx: 1100
  fy: 1100
  cx: 516
  cy: 386
  pose: {xyz: [290, -130, 700], rpy: [180, 0, 0]}
regions:
  pen_tray: {box: [160, 200, 50], pose: {xyz: [200, -250, 25]}}

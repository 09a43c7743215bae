# The scan cell of thesis Chapter 4 (§4.6.2, Fig. 4.10): an xArm7 holds a thin, shiny metal plate
# by one end under a fixed structured-light scanner the size of a Photoneo PhoXi M, and turns it
# to the views the tree chooses. The plate is handed over: at the start it is in the gripper, its
# centre 350 mm above the table under the camera, at a grasp the tree does not know.
scene: plate_nbc
units: mm
robot: {arm: xarm7, gripper: {opening: 50}}
objects:
  - {name: table, box: [1200, 1200, 20], pose: {xyz: [0, 0, -10]}}
held:
  name: plate
  part: cfp:0                # a test plate (cfp:K, clap:K) or a mesh file (.stl, .ply, .obj, with scale)
  material: shiny_metal      # seen within 75° of its normal, specular holes, outliers (docs/scan.md)
  at: {xyz: [450, 0, 350]}
camera:  # 450 mm above the plate's start, looking down; the image's up along +x
  width: 1032
  height: 772
  fx: 1100
  fy: 1100
  cx: 516
  cy: 386
  pose: {xyz: [450, 0, 800], rpy: [180, 0, -90]}

# The next-best-view cell of thesis Chapter 4 (§4.5, Table 4.3): the plate stands still, clamped on
# a stand, and the xArm7 carries the camera (eye in hand) to the views the tree chooses. The plate
# stands turned at random about its centre, 300 mm above the table; the tree does not know how.
scene: plate_nbv
units: mm
robot: {arm: xarm7, gripper: {opening: 50}}
objects:
  - {name: table, box: [1200, 1200, 20], pose: {xyz: [0, 0, -10]}}
  - {name: stand, cylinder: {radius: 6, length: 200}, pose: {xyz: [450, 0, 100]}}
placed:
  name: plate
  part: cfp:0                # a test plate (cfp:K, clap:K) or a mesh file (.stl, .ply, .obj, with scale)
  material: shiny_metal
  at: {xyz: [450, 0, 300]}
camera:  # the PhoXi M's optics on the hand: 70 mm beside the tcp, 60 mm behind it, looking along the tool axis
  width: 1032
  height: 772
  fx: 1100
  fy: 1100
  cx: 516
  cy: 386
  mount: tcp
  pose: {xyz: [70, 0, -60]}

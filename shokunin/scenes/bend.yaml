# The bending cell of thesis Chapter 5 (§5.3.1, Fig. 5.2): the bending machine on the table beside
# the arm, its bending roller turned by a stepper drive on CAN (CiA 402: docs/bender.md), and a
# camera above. The machine frame is the centre roller's axis on the machine's top plate
# (shokunin/skills/bend/bender.py); the object below is its 120 x 120 mm body under that plate.
scene: bend
units: mm
robot: {arm: xarm7, gripper_opening: 50}
objects:
  - {name: table, box: [1200, 1200, 20], pose: {xyz: [0, 0, -10]}}
  - {name: bender, box: [120, 120, 100], pose: {xyz: [250, 250, 50]}, role: machine}
camera:  # 600 mm above the machine, looking down
  width: 1032
  height: 772
  fx: 1100
  fy: 1100
  cx: 516
  cy: 386
  pose: {xyz: [250, 250, 700], rpy: [180, 0, -90]}

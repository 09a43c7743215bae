# The bending cell of thesis Chapter 5 (§5.3.1, Fig. 5.2): the bending machine on the table beside
# the arm, its bending roller turned by a stepper drive on CAN (CiA 402: docs/bender.md), a camera
# above, and the wire to bend (shokunin/drivers/wire.py). The machine frame is the centre roller's
# axis on the machine's top plate (shokunin/skills/bend/bender.py); the object below is its
# 120 x 120 mm body under that plate.
scene: bend
units: mm
robot: {arm: xarm7, gripper: {opening: 50}}
objects:
  - {name: table, box: [1200, 1200, 20], pose: {xyz: [0, 0, -10]}}
  - {name: bender, box: [120, 120, 100], pose: {xyz: [250, 250, 50]}, role: machine}
  - {name: wire_rest, box: [200, 40, 40], pose: {xyz: [300, -250, 20]}}
camera:  # 600 mm above the machine, looking down
  width: 1032
  height: 772
  fx: 1100
  fy: 1100
  cx: 516
  cy: 386
  pose: {xyz: [250, 250, 700], rpy: [180, 0, -90]}
# the wire to bend, straight, lying on its rest where the operator put it, its handle over the end
wire: {name: wire, material: steel, diameter: 2.9, length: 350, pose: {xyz: [150, -250, 41.45], rpy: [0, 0, -90]}}

tree: bend
description: >
  Bend a wire into a 3D shape with the arm and the bending machine (thesis Fig. 5.7, 5.13): home
  the machine and find it with the camera, parameterize the goal into bends (Algorithm 4), plan
  their order, the grasp and the arm's motions (Algorithm 5), take the wire; then bend by bend:
  into the bending pose, the angle the springback model says, the bend, a capture while the
  roller presses and one after release, and the model updated from the springback seen. The
  closed loops are the Retry and Fallback nodes: a motion that fails as it runs prunes that bend
  after the bends made and re-plans; an occluded or unfittable springback is looked at again
  from a re-posed wire (active measurement) or skips the update and keeps the latest model; a stalled bend is retried once after the drive is reset and homed, else
  the run stops safely (exit 3); the first bend is pressed twice, once measured and once corrected;
  the arm holds the wire compliant along the die while the roller turns, so the rollers' drag
  pulls the hand along rather than the wire through the fingers, and how far it yielded teaches
  the drag model, by which the hand draws the wire back before the next press; before each press
  the wire is seated in the rollers as the camera sees it (the bends made lie as bent, not as
  planned); a press whose roller turned well past its touch angle with no load on the drive bent
  nothing (the wire is not in the rollers): the wire is re-seated from a new capture and pressed
  again, and a second such press ends the run saying so.
params:
  scene: bend                # the cell (shokunin/scenes); the embedded drivers simulate it
  robot: ""                  # the arm on the cell's base: xarm7 (the scene's) or ur3
  shape: pentagon            # pentagon, polygon3d, curve3d, helix, spiral, triangle, hook, heart, chair, or a curve file (k x 3 points, mm)
  compensate: true           # false: every bend to the goal's angle, the springback measured but not corrected for
  active: true               # an occluded capture after release: re-pose the wire for another view before skipping the update
  compliant: true            # the arm yields along the die's tangent while the roller turns (false: it holds fast, the wire slides in the fingers)
  speed_deg_s: 30.0          # the bending roller's speed
  replans: 3                 # re-plans after a motion fails as it runs
  max_rmse_mm: 1.5           # the run fails when the wire, as seen, is further than this from the goal (ICP RMSE)
  final_tilt_deg: 45.0       # the final capture: lifted out and aside, then turned this much about x and y for more views
  planning_timeout_s: 120.0  # s the planner may take
result: [figures]
subtrees:
  press:
    root:
      Fallback:
        children:
          - Retry:
              name: bend again after a stall
              num_attempts: 2
              child:
                Fallback:
                  children:
                    - Bend: {angle_deg: "{roller_deg}", speed_deg_s: "${speed_deg_s}", reached_deg: "{reached_deg}", torque_permille: "{torque_permille}"}
                    - Sequence: {children: [RecoverBender, AlwaysFailure]}
          - SafeStop: {job: "{job}", step: "{step}"}
  bend_step:
    root:
      Sequence:
        children:
          - Retry:
              name: re-plan after a failed motion
              num_attempts: ${replans}
              child:
                Fallback:
                  children:
                    - MoveToBend: {job: "{job}", step: "{step}"}
                    - Sequence:
                        name: prune and re-plan
                        children:
                          - Replan: {job: "{job}", step: "{step}", timeout_s: "${planning_timeout_s}"}
                          - AlwaysFailure
          - SeatWire: {job: "{job}", step: "{step}", machine: "{machine}"}
          - PredictBend: {job: "{job}", step: "{step}", springback: "{springback}", compensate: "${compensate}", roller_deg: "{roller_deg}", touch_deg: "{touch_deg}", unmodelled: "{unmodelled}"}
          - Fallback:
              children:
                - Sequence:
                    children:
                      - HoldCompliant: {compliant: "${compliant}", drag: "{drag}", roller_deg: "{roller_deg}", touch_deg: "{touch_deg}", machine: "{machine}", held: "{held}"}
                      - SubTree: {id: press, _autoremap: true}
                      - PressedWire: {reached_deg: "{reached_deg}", touch_deg: "{touch_deg}", torque_permille: "{torque_permille}"}
                - Sequence:
                    name: re-seat and press again
                    children:
                      - ReleaseBender
                      - SeatWire: {job: "{job}", step: "{step}", machine: "{machine}", reseat: true}
                      - HoldCompliant: {compliant: "${compliant}", feed_forward: false, drag: "{drag}", roller_deg: "{roller_deg}", touch_deg: "{touch_deg}", machine: "{machine}", held: "{held}"}
                      - SubTree: {id: press, _autoremap: true}
                      - PressedWire: {reached_deg: "{reached_deg}", touch_deg: "{touch_deg}", torque_permille: "{torque_permille}"}
          - ReadDrag: {machine: "{machine}", held: "{held}", drag: "{drag}", reached_deg: "{reached_deg}", touch_deg: "{touch_deg}", drag_n: "{drag_n}", yield_mm: "{yield_mm}"}
          - SubTree: {id: capture, _autoremap: true, cloud: "{pressed}", at: "{pressed_at}"}
          - ReleaseBender
          - HoldFast
          - SubTree: {id: capture, _autoremap: true, cloud: "{released}", at: "{released_at}"}
          - Fallback:
              children:
                - Sequence:
                    name: measure springback and update the model
                    children:
                      - FitSpringback: {job: "{job}", step: "{step}", pressed: "{pressed}", pressed_at: "{pressed_at}", released: "{released}", released_at: "{released_at}", reached_deg: "{reached_deg}", touch_deg: "{touch_deg}", machine: "{machine}", measurement: "{measurement}"}
                      - UpdateSpringback: {measurement: "{measurement}", springback: "{springback}", reached_deg: "{reached_deg}", touch_deg: "{touch_deg}"}
                - Sequence:
                    name: measure after re-posing
                    children:
                      - RePoseHelps: {measurement: "{measurement}", active: "${active}"}
                      - CaptureReposed: {job: "{job}", machine: "{machine}", cloud: "{reposed}"}
                      - FitSpringback: {job: "{job}", step: "{step}", pressed: "{pressed}", pressed_at: "{pressed_at}", released: "{reposed}", released_at: "{released_at}", reached_deg: "{reached_deg}", touch_deg: "{touch_deg}", machine: "{machine}", measurement: "{measurement}"}
                      - UpdateSpringback: {measurement: "{measurement}", springback: "{springback}", reached_deg: "{reached_deg}", touch_deg: "{touch_deg}", reposed: true}
                - SkipSpringbackUpdate: {measurement: "{measurement}"}
          - Fallback:
              name: the two-time first bend
              children:
                - Inverter:
                    child:
                      SecondPressDue: {unmodelled: "{unmodelled}", springback: "{springback}"}
                - Sequence:
                    name: press again, corrected
                    children:
                      - PredictBend: {job: "{job}", step: "{step}", springback: "{springback}", compensate: "${compensate}", roller_deg: "{roller_deg}", touch_deg: "{touch_deg}", unmodelled: "{again}"}
                      - HoldCompliant: {compliant: "${compliant}", feed_forward: false, drag: "{drag}", roller_deg: "{roller_deg}", touch_deg: "{touch_deg}", machine: "{machine}", held: "{held}"}
                      - SubTree: {id: press, _autoremap: true}
                      - PressedWire: {reached_deg: "{reached_deg}", touch_deg: "{touch_deg}", torque_permille: "{torque_permille}"}
                      - ReleaseBender
                      - HoldFast
          - MarkBent: {job: "{job}", step: "{step}", measurement: "{measurement}", reached_deg: "{reached_deg}", touch_deg: "{touch_deg}", springback: "{springback}", drag_n: "{drag_n}", yield_mm: "{yield_mm}"}
  capture:
    root:
      Sequence:
        children:
          - SetBlackboard: {output_key: cloud, value: null}
          - ForceSuccess:
              child:
                Retry:
                  name: capture again
                  num_attempts: 3
                  child:
                    CaptureWire: {cloud: "{cloud}", at: "{at}"}
root:
  Sequence:
    name: bend
    children:
      - SetBlackboard: {output_key: figures, value: {}}
      - StartBend: {shape: "${shape}", goal: "{goal}", springback: "{springback}", drag: "{drag}"}
      - HomeBender
      - Retry:
          name: capture again
          num_attempts: 3
          child:
            DetectMachine: {machine: "{machine}"}
      - PlanBending: {goal: "{goal}", machine: "{machine}", timeout_s: "${planning_timeout_s}", job: "{job}", steps: "{steps}"}
      - PickWire: {job: "{job}"}
      - Loop:
          name: next bend
          items: "{steps}"
          value: "{step}"
          child:
            SubTree: {id: bend_step, _autoremap: true}
      - Fallback:
          name: the final capture
          children:
            - CaptureReposed: {job: "{job}", machine: "{machine}", tilt_deg: "${final_tilt_deg}", cloud: "{final}"}
            - Retry:
                name: capture again
                num_attempts: 3
                child:
                  CaptureWire: {machine: "{machine}", job: "{job}", cloud: "{final}"}
      - FinalShape: {job: "{job}", cloud: "{final}", rmse_mm: "{rmse_mm}"}
      - ScriptCondition: {name: within tolerance, code: "rmse_mm <= ${max_rmse_mm}"}

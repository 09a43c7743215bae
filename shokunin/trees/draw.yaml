tree: draw
description: >
  Draw on a 3D surface with pens picked from a tray (thesis Fig. 3.3): detect the pens and the
  surface, map the strokes, reason common grasps, pick a pen (RRT-Connect), show it to the
  camera and estimate its in-hand pose, plan the drawing motion with that pose, draw under force
  control; next stroke, next pen. The closed loops are the Retry and Fallback nodes: re-plan
  after a slippage from where Algorithm 2 resumes (the pen estimated in the hand again after an
  in-hand slip), regrasp when a stroke cannot be drawn with the grasp held or the pen has turned
  off its grasp, pick again when no grasp is left.
params:
  scene: cylinder            # the cell (shokunin/scenes); the embedded drivers simulate it
  robot: ""                  # the arm on the cell's base: ur3, xarm7 or panda ("": the scene's)
  drawing: circle            # circle, text:WORDS (a pen per letter, in turn) or a JSON/SVG stroke file (an SVG: its visible stroked shapes, at their physical size; fills and text are not drawn)
  size: 0.06                 # m: the drawing is fitted into size x size; native: it keeps its own size (not for circle)
  origin: []                 # [x, y, z] m in the surface's frame: the drawing's centre ([]: the top above the surface's centre)
  method: EI-P               # stroke mapping: projective, EI-P, EI-Q, EI-B, G-RBF, G-BP, SI, II
  target: mesh               # map onto the surface's model at its detected pose (mesh) or onto the camera's points of it (cloud)
  strategy: search-lift      # after a slippage: search (Algorithm 2: the pen turns ahead of or behind the plan), lift (the appendix: skip ahead) or search-lift (Algorithm 2; lift where it is trapped)
  force_control: true        # false: the planned path pressed 0.6 mm in, followed in position control, unwatched
  force_n: 3.0               # N along the pen while drawing
  speed: 0.02                # m/s along the stroke
  max_in_hand_error_mm: 15.0 # a pen further than this off its grasp is grasped again
  regrasps: 4                # grasps tried per pick
  recoveries: 6              # slippage recoveries per stroke
  min_coverage: 0.5          # the run fails when less of the goal than this was drawn
result: [figures]            # the draw nodes' figures (their `figures` port) go into the result event
subtrees:
  draw_stroke:
    root:
      Sequence:
        children:
          - Retry:
              name: re-plan after slippage
              num_attempts: ${recoveries}
              child:
                Fallback:
                  children:
                    - Sequence:
                        name: plan and draw
                        children:
                          - SetBlackboard: {output_key: slip, value: null}
                          - PlanStroke: {stroke: "{stroke}", in_hand: "{in_hand}", grasps: "{grasps}", progress: "{progress}", force_control: "${force_control}", motion: "{motion}"}
                          - DrawStroke:
                              stroke: "{stroke}"
                              motion: "{motion}"
                              in_hand: "{in_hand}"
                              force: ${force_n}
                              speed: ${speed}
                              force_control: ${force_control}
                              progress: "{progress}"
                              slip: "{slip}"
                    - Sequence:
                        name: turned in the fingers  # an in-hand slip: estimate the pen again; off its grasp (or unseen): leave the loop, regrasp
                        children:
                          - Slipped: {slip: "{slip}", kind: in_hand_slip}
                          - Inverter:
                              name: not in hand
                              child:
                                Sequence:
                                  name: estimate the pen again
                                  children:
                                    - ShowPen: {job: "{job}", grasps: "{grasps}"}
                                    - EstimateInHand: {pen: "{job.pen}", grasps: "{grasps}", in_hand: "{in_hand}", error_mm: "{in_hand_error_mm}"}
                                    - SetBlackboard: {output_key: turned_in_hand, value: "{in_hand}"}  # put back as it lies in the hand
                                    - ScriptCondition: {name: in hand, code: "in_hand_error_mm <= ${max_in_hand_error_mm}"}
                    - Inverter:
                        name: no slippage  # the plan or a motion failed: no re-plan helps, leave the loop
                        child:
                          Slipped: {slip: "{slip}"}
                    - Sequence:
                        name: skip along the stroke
                        children:
                          - ResumeAfterSlip: {stroke: "{stroke}", slip: "{slip}", strategy: "${strategy}", progress: "{progress}"}
                          - AlwaysFailure
          - StrokeDrawn: {stroke: "{stroke}", progress: "{progress}"}  # else the grasp cannot draw it: regrasp
  draw_with_pen:
    root:
      Sequence:
        children:
          - Retry:
              name: pick again
              num_attempts: 2
              child:
                Sequence:
                  children:
                    - Inverter:
                        name: not stuck  # the regrasps gave up: the same failure again with nothing changed
                        child:
                          Stuck: {stuck: "{stuck}"}
                    - ReasonGrasps: {job: "{job}", pens: "{pens}", grasps: "{grasps}"}
                    - Retry:
                        name: regrasp
                        num_attempts: ${regrasps}
                        child:
                          Sequence:
                            children:
                              - GraspsLeft: {grasps: "{grasps}"}
                              - Fallback:
                                  children:
                                    - Sequence:
                                        name: pick, check and draw
                                        children:
                                          - SetBlackboard: {output_key: turned_in_hand, value: null}  # held as picked: put back by its grasp
                                          - PickPen: {job: "{job}", pens: "{pens}", grasps: "{grasps}"}
                                          - ShowPen: {job: "{job}", grasps: "{grasps}"}
                                          - EstimateInHand: {pen: "{job.pen}", grasps: "{grasps}", in_hand: "{in_hand}", error_mm: "{in_hand_error_mm}"}
                                          - ScriptCondition: {name: in hand, code: "in_hand_error_mm <= ${max_in_hand_error_mm}"}
                                          - Loop:
                                              name: next stroke
                                              items: "{job.strokes}"
                                              value: "{stroke}"
                                              child:
                                                SubTree: {id: draw_stroke, _autoremap: true}
                                    - Sequence:
                                        name: next grasp
                                        children:
                                          - Fallback:
                                              children:
                                                - Inverter:
                                                    child:
                                                      HoldingPen: {pen: "{job.pen}"}
                                                - Sequence:
                                                    children:
                                                      - ReturnPen: {job: "{job}", pens: "{pens}", grasps: "{grasps}", in_hand: "{turned_in_hand}"}
                                                      - DetectObjects: {surface: "{surface}", pens: "{pens}"}  # where the pen lies now
                                          - InvalidateGrasp: {grasps: "{grasps}", reason: "the grasp cannot draw the strokes", stuck: "{stuck}"}
                                          - AlwaysFailure
          - ReturnPen: {job: "{job}", pens: "{pens}", grasps: "{grasps}", in_hand: "{turned_in_hand}"}
root:
  Sequence:
    name: draw
    children:
      - SetBlackboard: {output_key: figures, value: {}}  # the run's result: every draw node adds its own figures
      - SetBlackboard: {output_key: progress, value: {}}  # stroke -> next point to draw
      - DetectObjects: {surface: "{surface}", pens: "{pens}", surface_points: "{surface_points}"}
      - MapStrokes:
          drawing: ${drawing}
          size: ${size}
          origin: ${origin}
          method: ${method}
          target: ${target}
          pens: "{pens}"
          surface: "{surface}"
          surface_points: "{surface_points}"
          jobs: "{jobs}"
          goal: "{goal}"
      - Loop:
          name: next pen
          items: "{jobs}"
          value: "{job}"
          child:
            SubTree: {id: draw_with_pen, _autoremap: true}
      - ScoreDrawing: {goal: "{goal}", min_coverage: "${min_coverage}"}

tree: scan
description: >
  Scan a thin, shiny metal plate held by the robot with the fewest views (thesis Fig. 4.2, §4.6):
  capture, keep the plate's points, register them into the plate's frame by the arm's kinematics,
  complete the shape with the point completion network and rate its confidence; stop when the
  last views found little new surface, else choose the next best
  configuration of the arm and move there. The
  closed loops are the Retry and Fallback nodes: capture again after a dropped frame; register
  by ICP when the plate has slipped in the hand; fall back on the next-ranked candidate when a
  configuration cannot be reached, and decide again without the failed ones when none is left.
params:
  mode: nbc                  # nbc: the arm holds the plate under a fixed camera; nbv: the camera on the hand, the plate on a stand
  scene: plate_${mode}       # the cell (shokunin/scenes); the embedded drivers simulate it
  robot: ""                  # the arm on the cell's base ("": the scene's, the xArm7)
  plate: ""                  # the workpiece: cfp:K or clap:K (a test plate) or a mesh file ("": the scene's)
  method: proposed           # next configuration or view: proposed (eq. 4.4 / 4.3), random, dimensional, least_confident
  max_views: 10              # captures at most (a dropped one is not counted)
  stop: rule                 # rule (the cell's own data: the last views found little new surface), coverage (the simulation's ground truth, the thesis's protocol) or regions (the thesis's rule: every region holds > min_count points)
  max_new: null              # the rule: each of the last views found at most this share of its points new (null: the set-up's calibrated, scripts/stop_rule.json)
  views: null                # the rule: over this many last views (null: calibrated)
  min_count: 20              # the thesis's termination rule's threshold (stop: regions)
  target: 0.95               # the coverage that counts as scanned (stop: coverage)
  reach: 0.3                 # m: the plate's points lie within this of the hand
  min_fit: 0.5               # a view fitting the merged cloud less (ICP: much better) is misregistered: the plate slipped
  min_overlap: 0.3           # a view fitting the merged cloud less, by the kinematics and by ICP, is not merged: captured again
  max_spread: 0.0008         # m: a view whose points spread more off their surface is too noisy to merge: captured again
  max_off: 0.3               # a larger share of the final cloud more than 10 mm off its completed shape fails the scan
  output: plate.ply          # the mesh; the merged cloud beside it (plate_cloud.ply)
result: [figures]
subtrees:
  move_on:
    root:
      Retry:
        name: decide again
        num_attempts: 3
        child:
          Sequence:
            children:
              - NextConfiguration: {method: "${method}", cloud: "{cloud}", completed: "{completed}", regions: "{regions}", directions: "{directions}", hand_T_plate: "{hand_T_plate}", failed: "{failed}", candidates: "{candidates}", omega: "{omega}"}
              - Retry:
                  name: next candidate
                  num_attempts: 5
                  child:
                    Sequence:
                      children:
                        - CandidatesLeft: {candidates: "{candidates}"}
                        - Fallback:
                            children:
                              - MoveToCandidate: {candidates: "{candidates}", omega: "{omega}", hand_T_plate: "{hand_T_plate}"}
                              - Sequence:
                                  name: drop the candidate
                                  children:
                                    - DropCandidate: {candidates: "{candidates}", failed: "{failed}"}
                                    - AlwaysFailure
root:
  Sequence:
    name: scan
    children:
      - SetBlackboard: {output_key: figures, value: {}}
      - StartScan: {mode: "${mode}", max_new: "${max_new}", views: "${views}", stop_rule: "{stop_rule}", new_shares: "{new_shares}", cloud: "{cloud}", directions: "{directions}", hand_T_plate: "{hand_T_plate}", coverage: "{coverage}", completed: "{completed}"}
      - ForceSuccess:
          child:
            Retry:
              name: next view
              num_attempts: ${max_views}
              child:
                Sequence:
                  children:
                    - SetBlackboard: {output_key: failed, value: []}
                    - Retry:
                        name: capture again
                        num_attempts: 3
                        child:
                          CaptureView: {view: "{view}"}
                    - KeepPlate: {view: "{view}", reach: "${reach}", max_spread: "${max_spread}", points: "{points}"}
                    - Fallback:
                        children:
                          - RegisterView: {view: "{view}", points: "{points}", hand_T_plate: "{hand_T_plate}", min_fit: "${min_fit}", min_overlap: "${min_overlap}", cloud: "{cloud}", directions: "{directions}", mismatch: "{mismatch}", coverage: "{coverage}", new_shares: "{new_shares}"}
                          - Reregister: {view: "{view}", points: "{points}", mismatch: "{mismatch}", hand_T_plate: "{hand_T_plate}", cloud: "{cloud}", directions: "{directions}", coverage: "{coverage}", new_shares: "{new_shares}"}
                    - CompleteShape: {cloud: "{cloud}", hand_T_plate: "{hand_T_plate}", completed: "{completed}", regions: "{regions}"}
                    - Fallback:
                        children:
                          - ScanDone: {stop: "${stop}", stop_rule: "{stop_rule}", new_shares: "{new_shares}", regions: "{regions}", min_count: "${min_count}", coverage: "{coverage}", target: "${target}"}
                          - Sequence:
                              name: move on
                              children:
                                - SubTree: {id: move_on, _autoremap: true}
                                - AlwaysFailure
      - ReconstructMesh: {cloud: "{cloud}", completed: "{completed}", max_off: "${max_off}", output: "${output}"}
      - ScanDone: {stop: "${stop}", stop_rule: "{stop_rule}", new_shares: "{new_shares}", regions: "{regions}", min_count: "${min_count}", coverage: "{coverage}", target: "${target}"}

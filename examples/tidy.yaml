tree: tidy                        # required: the tree's id
description: Count three bumps, then wait.
params:                           # defaults; `--set n=5` overrides
  n: 3
  settle_s: 0.5
subtrees:
  bump:                           # defined here, or in a file of its own: {file: subtrees/bump.yaml}
    root:
      Sequence:
        children:
          - Increment: {key: target}
          - Log: {message: "bumped"}
root:
  Sequence:
    name: main                    # optional; names make the paths of errors and the journal
    children:
      - SetBlackboard: {output_key: count, value: 0}
      - Repeat:
          num_cycles: ${n}
          child:
            SubTree: {id: bump, target: "{count}"}
      - Compare: {key: count, op: "==", value: "${n}"}
      - Wait: {seconds: "${settle_s}"}

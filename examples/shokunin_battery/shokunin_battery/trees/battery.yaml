tree: battery
description: Go on only with enough charge; charge first when there is too little.
params:
  charge: 0.2        # the battery's charge at the start, 0-1
  threshold: 0.5
result: [charge]     # the result event carries the charge left
root:
  Sequence:
    children:
      - SetBlackboard: {output_key: charge, value: "${charge}"}
      - Fallback:
          name: enough charge
          children:
            - BatteryAbove: {charge: "{charge}", threshold: "${threshold}"}
            - Charge: {charge: "{charge}", rate: 1.0}
      - Log: {message: "charged: going"}

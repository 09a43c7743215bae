"""The benchmarks' last lines: each figure on a line of its own, then ``RESULT`` and the figures
as one JSON object (what scripts read)."""

import json


def report(result: dict) -> None:
    width = max(map(len, result))
    for name, value in result.items():
        print(f"{name:<{width}}  {value}")
    print("RESULT " + json.dumps(result))

#!/usr/bin/env python3
"""A broken implementation written as a separate program, as a vehicle team might.

It speaks the JSON-lines protocol of ``conformance/protocol.md`` with nothing
but the standard library and numpy, claims the ``frames`` capability, and
implements the two quaternion conversions exactly as the thesis's Listing B.1
does (the sign bug in element [2, 1], the division by 4w). Every other
operation is answered ``unsupported``. The suite must reject it.
"""

import json
import math
import sys

import numpy as np


def quaternion_matrix_function(q):
    x, y, z, w = q
    m = np.zeros((3, 3))
    m[0, 0] = 1 - 2 * y * y - 2 * z * z
    m[0, 1] = 2 * x * y - 2 * z * w
    m[0, 2] = 2 * x * z + 2 * y * w
    m[1, 0] = 2 * x * y + 2 * z * w
    m[1, 1] = 1 - 2 * x * x - 2 * z * z
    m[1, 2] = 2 * y * z - 2 * x * w
    m[2, 0] = 2 * x * z - 2 * y * w
    m[2, 1] = 2 * y * z - 2 * x * w  # Listing B.1 line 90: the sign is wrong
    m[2, 2] = 1 - 2 * x * x - 2 * y * y
    return m


def quaternion_from_matrix(q):
    w = math.sqrt(max(1 + q[0][0] + q[1][1] + q[2][2], 0.0)) * 0.5
    if w == 0.0:
        raise ZeroDivisionError("w = 0")
    return [
        (q[2][1] - q[1][2]) / (4 * w),
        (q[0][2] - q[2][0]) / (4 * w),
        (q[1][0] - q[0][1]) / (4 * w),
        w,
    ]


def answer(request):
    op, args = request.get("op"), request.get("args", {})
    if op == "hello":
        return {
            "result": {
                "name": "listing-b1",
                "version": "2020",
                "protocol_version": "1.0",
                "capabilities": ["frames"],
            }
        }
    if op == "quaternion_to_matrix":
        q = args["q"]
        if not isinstance(q, list) or len(q) != 4:
            return {"error": {"kind": "invalid_argument", "argument": "q", "message": "len"}}
        return {"result": {"R": quaternion_matrix_function(q).tolist()}}
    if op == "matrix_to_quaternion":
        return {"result": {"q": quaternion_from_matrix(args["R"])}}
    return {"error": {"kind": "unsupported", "argument": None, "message": f"no {op}"}}


def main():
    for line in sys.stdin:
        request = json.loads(line)
        if request.get("op") == "stop":
            print(json.dumps({"id": request.get("id"), "result": {}}), flush=True)
            return 0
        try:
            reply = answer(request)
        except Exception as exc:
            reply = {"error": {"kind": "unsupported", "argument": None, "message": repr(exc)}}
        reply["id"] = request.get("id")
        print(json.dumps(reply), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

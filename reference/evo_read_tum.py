#!/usr/bin/env python3
"""Reads a TUM trajectory file with evo, the way `evo_ape tum` does, and reports what it read.

Part of vistir's reference harness (reference/README.md): JSON in on stdin, JSON out on stdout.

Input:  {"path": "/abs/path/truth.tum"}
Output: {"tool": "evo", "version": "...", "poses": N,
         "timestamps": [...], "positions_xyz": [[x, y, z], ...],
         "orientations_quat_wxyz": [[w, x, y, z], ...],
         "path_length_m": <evo's PosePath3D.path_length>}
"""

from __future__ import annotations

import json
import sys


def main() -> int:
    try:
        request = json.load(sys.stdin)
    except json.JSONDecodeError as exc:
        print(f"evo_read_tum.py: stdin is not JSON: {exc}", file=sys.stderr)
        return 2
    unknown = set(request) - {"path"}
    if unknown or "path" not in request:
        print(f"evo_read_tum.py: expected exactly the key 'path', got {sorted(request)}", file=sys.stderr)
        return 2

    import evo
    from evo.tools import file_interface

    traj = file_interface.read_tum_trajectory_file(request["path"])
    json.dump(
        {
            "tool": "evo",
            "version": evo.__version__,
            "poses": int(traj.num_poses),
            "timestamps": traj.timestamps.tolist(),
            "positions_xyz": traj.positions_xyz.tolist(),
            "orientations_quat_wxyz": traj.orientations_quat_wxyz.tolist(),
            "path_length_m": float(traj.path_length),
        },
        sys.stdout,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

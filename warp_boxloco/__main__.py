"""Command line of warp_boxloco: `python -m warp_boxloco {demo,plan} ...`."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {
        "demo": ("warp_boxloco.demo", "drop the humanoid on the ground under stable PD and report"),
        "plan": ("warp_boxloco.planner.cli", "plan the primitive path and waypoints of a USD scene"),
    }
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in commands:
        print("usage: python -m warp_boxloco {" + ",".join(commands) + "} [options]\n")
        for name, (_, text) in commands.items():
            print(f"  {name:6s} {text}")
        return 0 if not argv or argv[0] in ("-h", "--help") else 2
    import importlib

    module = importlib.import_module(commands[argv[0]][0])
    return int(module.main(argv[1:]) or 0)


if __name__ == "__main__":
    sys.exit(main())

"""The shipped cases' Foxglove layouts (recorders/cases/layouts/CASE.json), made from each
case's names and static scene by smarla_logs.logformat.layout.foxglove_layout:

    python tools/foxglove_layouts.py   (in a checkout's root; rewrites the three files)

tests/test_foxglove.py checks each file names only topics and fields that a recording of its
case and that recording's replay overlay have.
"""

from __future__ import annotations

import json
from pathlib import Path

from recorders.cases import get_case
from smarla_logs.logformat.layout import foxglove_layout

# The state plotted by name: all of a small state; of Highway's 25 values the ego vehicle's.
SHOWN = {"highway": ("v0_x", "v0_y", "v0_vx", "v0_vy")}


def main() -> None:
    for name in ("cartpole", "mountaincar", "highway"):
        case = get_case(name)
        env = case.make_env()
        try:
            case = case.resolved(env)
        finally:
            env.close()
        view = case.static_scene().view if case.static_scene is not None else None
        layout = foxglove_layout(
            case.state_fields, case.action_names, view, state_shown=SHOWN.get(name)
        )
        target = Path(case.foxglove_layout)
        target.write_text(json.dumps(layout, indent=2) + "\n")
        print(f"wrote {target}")


if __name__ == "__main__":
    main()

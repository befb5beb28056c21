#!/usr/bin/env python3
"""Delete the configuration keys that quaid no longer has from saved configurations (a run's
config.toml, a shipped policy's): quaid refuses an unknown key, so a run folder saved before
would not resume or evaluate. Each key goes only from the section it lived in; the values all
were the ones now fixed in code (README "Removed switches"), so nothing else changes.

    learner/scripts/drop-removed-keys.py runs/*/config.toml learner/results/policies/*/config.toml
"""

import re
import sys

# section -> keys removed from it ("" = the top level).
REMOVED = {
    "run": {"warmup_sigma", "turn_noise_hold_steps"},
    "observation": {"clock_hz"},
    "action": {"range"},
    "td3": {"adam_epsilon"},
    "link": {"queue"},
    "twin.platform": {"wall_height_m", "reset", "reset_yaw", "reset_margin_m", "stuck_enabled"},
    "twin.gait": {"ramp_s"},
}


def main() -> None:
    for path in sys.argv[1:]:
        lines = open(path).read().splitlines(keepends=True)
        section, kept, dropped = "", [], []
        for line in lines:
            header = re.match(r"\s*\[([^\]]+)\]\s*$", line)
            if header:
                section = header.group(1).strip()
            key = re.match(r"\s*([A-Za-z0-9_]+)\s*=", line)
            if key and key.group(1) in REMOVED.get(section, ()):
                dropped.append(f"{section}.{key.group(1)}")
                continue
            kept.append(line)
        if dropped:
            open(path, "w").write("".join(kept))
            print(f"{path}: dropped {', '.join(dropped)}")


if __name__ == "__main__":
    main()

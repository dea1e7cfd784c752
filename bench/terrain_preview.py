"""Write a PNG preview of the h1_rough terrain:  python bench/terrain_preview.py docs/terrain.png"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from jaxloco.sim import terrain


def main() -> int:
    out = sys.argv[1] if len(sys.argv) > 1 else "terrain.png"
    from envs import h1_rough

    cfg = h1_rough.default_config().terrain
    print(terrain.preview(terrain.generate(cfg), out))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""`cfmpfc viz [WHAT]`: meshcat scenes (served on 127.0.0.1) and self-contained HTML; `scene` by default."""
from cfmpfc.commands import register_group

MEMBERS = {
    "scene": "cfmpfc.bench.viz_scene",
    "cfmpfc": "cfmpfc.bench.viz_cfmpfc",
    "perception": "cfmpfc.bench.viz_perception",
}


def register(sub) -> None:
    register_group(sub, "viz", __doc__.split(":", 1)[1].strip(), MEMBERS, default="scene")

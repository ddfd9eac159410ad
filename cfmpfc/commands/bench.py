"""`cfmpfc bench WHAT`: benchmarks measured side by side against their peers."""
from cfmpfc.commands import register_group

MEMBERS = {
    "mpfc": "cfmpfc.bench.mpfc",
    "stones": "cfmpfc.bench.stones",
    "dynamics": "cfmpfc.bench.dynamics",
    "perception": "cfmpfc.bench.perception",
}


def register(sub) -> None:
    register_group(sub, "bench", __doc__.split(":", 1)[1].strip(), MEMBERS)

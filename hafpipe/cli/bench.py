"""``hafpipe bench …`` — benchmark commands (each defined in its own module)."""
from __future__ import annotations

import click

from .params import LazyGroup

BENCHES = {
    "synthetic": "hafpipe.bench.synthetic:synthetic_command",
    "robustness": "hafpipe.bench.robustness:robustness_command",
    "rhe": "hafpipe.bench.rhe_speed:rhe_speed_command",
    "normals": "hafpipe.bench.normals:normals_command",
    "affine-speed": "hafpipe.bench.affine_speed:affine_speed_command",
    "affine": "hafpipe.bench.affine:affine_command",
}


@click.group(cls=LazyGroup, lazy=BENCHES)
def bench():
    """Benchmarks that write CSV, markdown tables and plots."""

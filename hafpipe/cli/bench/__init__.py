"""``hafpipe bench …`` — benchmark commands.

Each command lives in a module of this package, imported only when used; it
parses its options and calls the benchmark's library function in
:mod:`hafpipe.bench` (which never imports click).
"""
from __future__ import annotations

import click

from ..params import LazyGroup

BENCHES = {
    "synthetic": "hafpipe.cli.bench.synthetic:synthetic_command",
    "robustness": "hafpipe.cli.bench.robustness:robustness_command",
    "rhe": "hafpipe.cli.bench.speed:rhe_speed_command",
    "normals": "hafpipe.cli.bench.normals:normals_command",
    "affine-speed": "hafpipe.cli.bench.speed:affine_speed_command",
    "affine": "hafpipe.cli.bench.affine:affine_command",
    "scale": "hafpipe.cli.bench.scale:scale_command",
    "working-size": "hafpipe.cli.bench.scale:working_size_command",
    "uncertainty": "hafpipe.cli.bench.uncertainty:uncertainty_command",
    "sample-noise": "hafpipe.cli.bench.sample_noise:sample_noise_command",
    "speed": "hafpipe.cli.bench.speed_pipeline:speed_command",
    "stage-scaling": "hafpipe.cli.bench.speed_pipeline:stage_scaling_command",
}


@click.group(cls=LazyGroup, lazy=BENCHES)
def bench():
    """Benchmarks that write CSV, markdown tables and plots."""

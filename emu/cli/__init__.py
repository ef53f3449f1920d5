"""The ``emu`` command line: thin click commands over the packages (one module a group)."""

from __future__ import annotations

import click

from emu import __version__
from emu.cli.frame import frame
from emu.cli.live import vtn
from emu.cli.radio import radio
from emu.cli.run import collate, run, validate
from emu.cli.study import figures, reproduce, sweep
from emu.cli.trace import trace
from emu.cli.view import view
from radio import build_description


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
# after the commands' imports, so the codec's modules are among those it reports
@click.version_option(
    __version__, prog_name="emu", message=f"%(prog)s %(version)s ({build_description()})"
)
def main() -> None:
    """dr-emu: emulate demand-response power control networks over IEEE 802.15.4g.

    Start with `emu run scenarios/5000_houses.yaml`, the paper's headline experiment
    (5000 houses, 9 clusters, one emulated hour). Results go to results/<name>-seed<seed>/.
    """


for command in (
    validate, run, collate, view, vtn, frame, radio, trace, sweep, figures, reproduce,
):  # fmt: skip
    main.add_command(command)

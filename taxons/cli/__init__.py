"""The ``taxons`` command line (click): one group, its commands in the modules beside this
one, each holding click and printing only: :mod:`~taxons.cli.runs` (``start``, ``resume``,
``campaign``, ``reproduce``), :mod:`~taxons.cli.stores` (``status``, ``verify``, ``report``,
``view``, ``upgrade``) and :mod:`~taxons.cli.repertoire` (``export``, ``replay``, ``reach``)."""

import click

from taxons import __version__
from taxons.cli import repertoire, runs, stores

__all__ = ["main"]


@click.group()
@click.version_option(__version__, prog_name="taxons")
@click.option(
    "--allow-module",
    "allow",
    multiple=True,
    metavar="MODULE",
    help="Let a store's or digest's 'module:Class' environment import MODULE (a job file "
    "passed on the command line allows its own); repeat for several.",
)
def main(allow: tuple[str, ...]) -> None:
    """TAXONS: a repertoire of diverse controllers learnt from final camera frames."""
    if allow:
        from taxons.util.allowed import allow_module

        for module in allow:
            allow_module(module)


for command in (
    runs.start,
    runs.resume,
    stores.status,
    stores.view,
    stores.verify,
    stores.upgrade,
    repertoire.export,
    repertoire.replay,
    repertoire.reach,
    runs.campaign,
    stores.report,
    runs.reproduce,
):
    main.add_command(command)

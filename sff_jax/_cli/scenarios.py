"""`sff-jax scenarios`: list the presets, or print one as a scenario file or JSON."""

import argparse

from sff_jax._cli.common import (
    EXIT_OK,
    UsageError,
    print_json,
)
from sff_jax._scenario.presets import DEFAULT_SCENARIO, PRESETS, get_scenario
from sff_jax._scenario.toml_file import scenario_to_toml


def run(args) -> int:
    if args.action is None and (args.name is not None or args.toml):
        raise UsageError("scenarios: give `show NAME` to print one preset (e.g. "
                         f"sff-jax scenarios show {DEFAULT_SCENARIO} --toml)")
    if args.action == "show":
        if args.name is None:
            raise UsageError("scenarios show: give a preset name (sff-jax scenarios lists them)")
        if args.toml and args.json:
            raise UsageError("scenarios show: --toml or --json, not both")
        try:
            scenario = get_scenario(args.name)
        except KeyError as err:
            raise UsageError(err.args[0]) from None
        if args.json:
            print_json(scenario.summary())
        else:  # a scenario file to start from (loads back as the same scenario)
            print(scenario_to_toml(scenario), end="")
        return EXIT_OK
    records = [s.summary() for s in PRESETS.values()]
    if args.json:
        print_json({"scenarios": records})
        return EXIT_OK
    header = f"{'name':<18} {'chief a [km], e, i [deg]':<26} {'deputy rho [km]':<16} {'t_f [s]':>8}"
    print(header)
    print("-" * len(header))
    for s in PRESETS.values():
        c = s.chief
        chief = f"{c.a_km:g}, {c.e:g}, {c.i_deg:g}" + (" +J2" if s.j2 else "")
        print(f"{s.name:<18} {chief:<26} {f'{s.initial.rho_km:g} -> {s.final.rho_km:g}':<16} "
              f"{s.tf_s:>8g}  {s.notes}")
    return 0



def arguments(p: argparse.ArgumentParser) -> None:
    """`sff-jax scenarios`: its description and arguments."""
    p.description = ("List the canonical scenario presets "
                     "(docs/scenario-file.md, presets); `scenarios show NAME` prints one as a "
                     "scenario file to start from (or as JSON with --json).")
    p.add_argument("action", nargs="?", choices=["show"], help="show: print one preset")
    p.add_argument("name", nargs="?", metavar="NAME", help="the preset to show")
    p.add_argument("--toml", action="store_true",
                   help="with show: print the preset as a scenario file (the default)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run)



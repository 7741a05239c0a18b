"""``pneugym simulate``: one fluid simulation (default: the paper's Fig. 4 run) to JSON."""

from pneugym.commands._options import add_actuator_options, add_grid_options

NAME = "simulate"
HELP = "run one fluid simulation (default: paper Fig. 4, inlet step to 1 bar) and write JSON"


def add_arguments(p):
    p.add_argument("--json", metavar="FILE", help="write the result here (default: print a summary only)")
    p.add_argument("--times", default="0.1,0.25,0.5,1,2,3,4,5", help="output times, s, comma list")
    add_actuator_options(p)
    p.add_argument("--p-in", type=float, default=1e5, help="inlet gauge pressure after the step at t=0, Pa (default 1e5)")
    p.add_argument("--outlet", default="sealed", help="far end: 'sealed' or a gauge pressure in Pa (default sealed)")
    p.add_argument("--rtol", type=float, default=1e-4, help="relative tolerance per step (default 1e-4)")
    add_grid_options(p)


def run(args) -> int:
    import json

    from pneugym.fluid.geometry import BladderActuator
    from pneugym.fluid.simulate import parse_times, simulate
    from pneugym.fluid.stepper import Gas

    act = BladderActuator(length=args.length, n_bladders=args.bladders, r_channel=args.r_channel,
                          r_bladder=args.r_bladder, w_channel=args.wall, w_bladder=args.wall,
                          youngs=args.youngs)
    gas = Gas(viscosity=args.viscosity, p_atm=args.p_atm)
    res = simulate(act, model=args.model, gas=gas, times=parse_times(args.times), p_in=args.p_in,
                   outlet=args.outlet, rtol=args.rtol, cells_per_channel=args.cells_per_channel,
                   cells_per_bladder=args.cells_per_bladder, longwave_cells=args.longwave_cells,
                   backend=args.backend)
    out = res.to_json()
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    last = res.p_bladder[-1]
    print(f"{args.model}: t = {res.t[-1]:g} s, bladder pressures {last.min():.4g}..{last.max():.4g} Pa, "
          f"far end {res.p_end[-1]:.4g} Pa; {out['steps']} steps, {out['rejected_steps']} rejected, "
          f"{out['newton_iterations']} Newton iterations; solver {1e3 * res.solver_seconds:.2f} ms; "
          f"mass balance error {out['mass_balance_error']:.1e}" + (f"; wrote {args.json}" if args.json else ""))
    return 0

"""``pneugym simulate``: one fluid simulation (default: the paper's Fig. 4 run) to JSON."""

NAME = "simulate"
HELP = "run one fluid simulation (default: paper Fig. 4, inlet step to 1 bar) and write JSON"


def add_arguments(p):
    d = dict(length=0.10, bladders=10, r_channel=50e-6, r_bladder=1e-3, wall=5e-6, youngs=10e6,
             viscosity=18.5e-6, p_in=1e5, p_atm=1e5)  # shown in --help; checked against the dataclasses in tests
    p.add_argument("--json", metavar="FILE", help="write the result here (default: print a summary only)")
    p.add_argument("--model", default="resolved", help="resolved (Eq. 11/17) or longwave (Eq. 20); default resolved")
    p.add_argument("--times", default="0.1,0.25,0.5,1,2,3,4,5", help="output times, s, comma list")
    p.add_argument("--bladders", type=int, default=d["bladders"], help="number of bladders N (default 10)")
    p.add_argument("--length", type=float, default=d["length"], help="actuator length L, m (default 0.1)")
    p.add_argument("--r-channel", type=float, default=d["r_channel"], help="connecting-channel radius r_1, m (default 50e-6)")
    p.add_argument("--r-bladder", type=float, default=d["r_bladder"], help="bladder radius r_2, m (default 1e-3)")
    p.add_argument("--wall", type=float, default=d["wall"], help="wall thickness of channels and bladders, m (default 5e-6)")
    p.add_argument("--youngs", type=float, default=d["youngs"], help="Young's modulus E, Pa (default 10e6)")
    p.add_argument("--viscosity", type=float, default=d["viscosity"], help="gas viscosity mu, Pa s (default 18.5e-6)")
    p.add_argument("--p-in", type=float, default=d["p_in"], help="inlet gauge pressure after the step at t=0, Pa (default 1e5)")
    p.add_argument("--p-atm", type=float, default=d["p_atm"], help="atmospheric (absolute) pressure, Pa (default 1e5)")
    p.add_argument("--outlet", default="sealed", help="far end: 'sealed' or a gauge pressure in Pa (default sealed)")
    p.add_argument("--rtol", type=float, default=1e-4, help="relative tolerance per step (default 1e-4)")
    p.add_argument("--cells-per-channel", type=int, default=4, help="resolved model: cells per connecting channel (default 4)")
    p.add_argument("--cells-per-bladder", type=int, default=1, help="resolved model: cells per bladder (default 1)")
    p.add_argument("--longwave-cells", type=int, default=None, help="long-wave model: number of cells (default max(40, 4N))")
    p.add_argument("--backend", default="auto", help="auto, numba or reference (default auto)")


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

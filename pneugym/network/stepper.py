"""The readable reference stepper of a network (numpy): the specification a compiled
network kernel will later transcribe (issue 16; docs/network.md).

Subset of this first version: channels (Tube, Actuator: their ``Grid`` cells), nodes with
volume > 0 (gas (p + p_atm) V, a rigid volume), PressureSource / Atmosphere (a held node,
of any volume), LinearValve and Orifice (ISO 6358) between nodes, channel ends joined to
nodes, sealed far ends. Anything else is refused with a ParameterError.

**One unknown vector** x: every channel's cell pressures (channel after channel, in the
order of the network's components), then every free node's pressure. Held nodes are not
unknowns; their pressures sit after x in the extended vector ``P = [x, held]`` that the
face lists index.

**Faces.** Every flux is a *face* from one entry of P to another, F(p_a, p_b) with its two
derivatives, added as -F to a and +F to b (so the fluxes telescope and the gas of the
network changes only by what the held nodes pass). Faces: a channel's inner faces (the
fluid layer's ``_Channel``: exact Kirchhoff flux, harmonic interface across law jumps);
each channel end joined to a node (the Kirchhoff flux over the half cell between the end
face, held at the node pressure, and the end cell -- the face law of FluidStepper's
"pressure" inlet, so a channel behind a PressureSource is exactly FluidStepper's channel);
each valve (its ``flow`` at absolute pressures).

**Time scheme.** The one of :mod:`pneugym.fluid.scheme` (Alexander's SDIRK2 in mass form,
the same stage weights, Newton tolerances and verdicts, the same predictors). The Newton
matrix dm/dx - G h df/dx is block-tridiagonal channels coupled through the node unknowns;
this version solves it with a **sparse direct solve of the whole system**
(``scipy.sparse.linalg.spsolve``, exact; the Schur elimination onto the nodes is for the
kernel). Newton iterates are kept in the step's maximum-principle box. Unlike the fluid
reference, Newton here always evaluates the fluxes after its last correction (no
linearised acceptance), so the fluxes carried on are those of the returned pressures.
Steps are fixed (``fixed_step``); adaptive steps are still to come.

**Mass.** The carried state is the gas of every unknown (cells and free nodes), updated
with the stages' fluxes as a compensated sum; the gas passed by the held nodes (sources,
atmosphere) is integrated with the same weights as a double-double, so
``total_gas() - source_inflow() - initial gas`` stays at round-off.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from pneugym.errors import ParameterError, check_positive
from pneugym.fluid import scheme as sc
from pneugym.fluid._reference import _BC, _Channel
from pneugym.network.components import CHANNELS, Atmosphere, LinearValve, Node, Orifice, PressureSource


class NetworkStepper:
    """Advance one network in time (numpy reference, fixed steps).

    network : a :class:`~pneugym.network.Network` of the supported subset (module docstring)
    fixed_step : default step (s) for :meth:`advance`
    initial_pressure : gauge pressure of every cell and free node at the start (Pa)
    """

    def __init__(self, network, *, fixed_step: float | None = None, initial_pressure: float = 0.0,
                 rtol: float = 1e-4):
        network.validate()
        self.network = network
        gas = network.gas
        self.p_atm, self.mu = float(gas.p_atm), float(gas.viscosity)
        self.rtol = float(rtol)
        self.fixed_step = None if fixed_step is None else check_positive("fixed_step", fixed_step, "s", scalar=True)
        self._assemble(network)
        n = self.n_unknowns
        self.x = np.full(n, float(initial_pressure))
        self._gas = self._masses(self.x)[0]       # carried gas of every unknown, Pa m^3
        self._gas_lo = np.zeros(n)                # its compensation (Neumaier)
        self._inflow = [0.0, 0.0]                 # integrated gas from held nodes (double-double)
        self._gas0 = math.fsum(self._gas)
        self.t = 0.0
        self.counters = np.zeros(len(sc.COUNTER_NAMES), dtype=np.int64)

    # --- assembly ------------------------------------------------------------------
    def _assemble(self, net) -> None:
        comps = net.components
        holders = {}
        for c in net.of_type(PressureSource, Atmosphere):
            holders[net.node_of(c.name, "out")] = c.pressure_pa
        for c in comps.values():
            if not isinstance(c, (Node, PressureSource, Atmosphere, LinearValve, Orifice) + CHANNELS):
                if getattr(c, "ports", ()):  # sensors have no ports and are ignored here
                    raise ParameterError(f"NetworkStepper: {c.kind} {c.name!r} is not supported yet "
                                         f"(channels, nodes, pressure sources, atmosphere, linear valves "
                                         f"and orifices)")
        # channels: cell ranges in x
        self.channels = []
        offset = 0
        for c in net.of_type(*CHANNELS):
            g = c.grid()
            ch = _Channel(g.widths, g.laws, g.same_law, self.p_atm, self.mu)
            self.channels.append({"name": c.name, "grid": g, "op": ch, "lo": offset, "n": g.n_cells,
                                  "inlet": net.node_of(c.name, "inlet"),
                                  "far": net.node_of(c.name, "far") if "far" in c.ports else None})
            offset += g.n_cells
        self.n_cells = offset
        # nodes: free ones are unknowns after the cells, held ones after x
        self.free_nodes, self.held_nodes, self.node_index = [], [], {}
        volumes = []
        for node in net.nodes:
            if node.name in holders:
                self.held_nodes.append(node.name)
            else:
                if not node.volume_m3 > 0:
                    raise ParameterError(f"NetworkStepper: node {node.name!r} has volume_m3 = 0; this version "
                                         f"needs a volume at every node not held by a source")
                self.node_index[node.name] = offset + len(self.free_nodes)
                self.free_nodes.append(node.name)
                volumes.append(node.volume_m3)
        self.n_unknowns = offset + len(self.free_nodes)
        for j, name in enumerate(self.held_nodes):
            self.node_index[name] = self.n_unknowns + j
        self.held_p = np.array([holders[n] for n in self.held_nodes], float)
        self.node_volume = np.array(volumes, float)
        self.valves = [(v, self.node_index[net.node_of(v.name, "in")], self.node_index[net.node_of(v.name, "out")])
                       for v in net.of_type(LinearValve, Orifice)]
        self._sealed = _BC(sc.BC_SEALED, 0.0, 0.0, sc.BC_SEALED, 0.0)

    # --- the operator ----------------------------------------------------------------
    def _masses(self, x):
        """Gas of every unknown and its derivative dm/dx (cells: the channel law; nodes: V)."""
        m, dm = np.empty_like(x), np.empty_like(x)
        for c in self.channels:
            s = slice(c["lo"], c["lo"] + c["n"])
            m[s], dm[s] = c["op"].mass(x[s])
        s = slice(self.n_cells, self.n_unknowns)
        m[s] = (x[s] + self.p_atm) * self.node_volume
        dm[s] = self.node_volume
        return m, dm

    def _faces(self, x):
        """Every face (a, b, F, dF/dp_a, dF/dp_b): flux F from entry a to entry b of
        P = [x, held pressures]."""
        P = np.concatenate([x, self.held_p])
        ia, ib, F, da, db = [], [], [], [], []
        for c in self.channels:
            lo, n, op = c["lo"], c["n"], c["op"]
            p = P[lo:lo + n]
            if n > 1:  # inner faces, with the fluid layer's face laws
                pl, pr = p[:-1], p[1:]
                fk, dak, dbk = op._kirchhoff(op.left, pl, pr, op.dist)
                if (~op.same).any():
                    fi, dai, dbi = op._interface(pl, pr)
                    fk, dak, dbk = (np.where(op.same, fk, fi), np.where(op.same, dak, dai),
                                    np.where(op.same, dbk, dbi))
                ia.append(np.arange(lo, lo + n - 1))
                ib.append(np.arange(lo + 1, lo + n))
                F.append(fk)
                da.append(dak)
                db.append(dbk)
            # the inlet face: node -> first cell over the half cell (FluidStepper's pressure inlet)
            k = self.node_index[c["inlet"]]
            r = op._kirchhoff(op.first, P[k:k + 1], p[:1], np.array([0.5 * op.h[0]]))
            ia.append([k])
            ib.append([lo])
            F.append(r[0])
            da.append(r[1])
            db.append(r[2])
            if c["far"] is not None:  # the far face: last cell -> node
                k = self.node_index[c["far"]]
                r = op._kirchhoff(op.last, p[-1:], P[k:k + 1], np.array([0.5 * op.h[-1]]))
                ia.append([lo + n - 1])
                ib.append([k])
                F.append(r[0])
                da.append(r[1])
                db.append(r[2])
        for v, a, b in self.valves:
            q, dqa, dqb = v.flow(P[a] + self.p_atm, P[b] + self.p_atm, self.network.gas)
            ia.append([a])
            ib.append([b])
            F.append([q])
            da.append([dqa])
            db.append([dqb])
        cat = lambda parts, t=float: np.concatenate([np.asarray(q, t) for q in parts])  # noqa: E731
        return cat(ia, int), cat(ib, int), cat(F), cat(da), cat(db)

    def _fluxes(self, x):
        """Net inflow rate f of every unknown, the net inflow from the held nodes, the sparse
        Jacobian df/dx, and per unknown the sum of |F| over its faces (round-off scale)."""
        n = self.n_unknowns
        ia, ib, F, da, db = self._faces(x)
        f = np.zeros(n + len(self.held_p))
        np.add.at(f, ia, -F)
        np.add.at(f, ib, F)
        gross = np.zeros_like(f)
        np.add.at(gross, ia, np.abs(F))
        np.add.at(gross, ib, np.abs(F))
        source = -float(np.sum(f[n:]))   # what the held nodes pass into the network
        # df_a = -F -> J[a, a] -= da, J[a, b] -= db ; df_b = +F -> J[b, a] += da, J[b, b] += db
        rows = np.concatenate([ia, ia, ib, ib])
        cols = np.concatenate([ia, ib, ia, ib])
        vals = np.concatenate([-da, -db, da, db])
        keep = (rows < n) & (cols < n)
        jac = sp.csc_matrix((vals[keep], (rows[keep], cols[keep])), shape=(n, n))
        return f[:n], source, jac, gross[:n]

    # --- Newton ----------------------------------------------------------------------
    def _newton(self, x, psi, c, box, tol_abs, tol_rel):
        """Newton for m(x) - c f(x) = psi, iterates clipped to ``box``: (x, f, source) or None."""
        prev = 0.0
        for it in range(sc.NEWTON_MAX_ITER + 1):
            with np.errstate(all="ignore"):
                f, source, jac, gross = self._fluxes(x)
                mval, dm = self._masses(x)
                self.counters[sc.N_FLUXES] += 1
                r = mval - psi - c * f
                floor = sc.ROUNDOFF_FLOOR * (mval + np.abs(psi) + c * gross)
                norm = float(np.max(np.abs(r) / (dm * (tol_abs + tol_rel * np.abs(x)) + floor)))
            if not norm <= 1e300:
                return None
            verdict = sc.newton_verdict(it, norm, prev)
            if verdict == sc.NEWTON_CONVERGED:
                return x, f, source
            if verdict == sc.NEWTON_FAILED:
                return None
            prev = norm
            a = sp.diags(dm, format="csc") - c * jac
            with np.errstate(all="ignore"):
                dx = spsolve(a, -r)
            self.counters[sc.N_NEWTON] += 1
            self.counters[sc.N_JACOBIANS] += 1
            if not np.all(np.isfinite(dx)):
                return None
            x = np.clip(x + dx, box[0], box[1])
            if np.any(x + self.p_atm <= 0):
                return None
        return None

    # --- time stepping -----------------------------------------------------------------
    def advance(self, dt: float, *, fixed_step: float | None = None) -> "NetworkStepper":
        """Advance by ``dt`` seconds in steps of ``fixed_step`` (or the constructor's; the last
        step is shortened to land on t + dt). On a failed step, SolverError-like
        RuntimeError and the state is left as it was."""
        dt = check_positive("dt", dt, "s", scalar=True)
        h_fix = fixed_step if fixed_step is not None else self.fixed_step
        if h_fix is None:
            raise ParameterError("NetworkStepper.advance needs fixed_step (adaptive steps are still to come)")
        h_fix = check_positive("fixed_step", h_fix, "s", scalar=True)
        saved = (self.x.copy(), self._gas.copy(), self._gas_lo.copy(), list(self._inflow))
        span, t = float(dt), 0.0
        # Newton's tolerance with fixed steps, and the atol of the box margin: as FluidStepper
        tol = sc.newton_tolerances(h_fix, 0.0, self.rtol, self.p_atm)
        held = list(self.held_p)
        atol = self.rtol * max(np.abs(self.x).max(), max(np.abs(held)) if held else 0.0, 1.0)
        x_old = x1_old = None
        h_old, n_acc = 0.0, 0
        while t < span:
            h = h_fix
            last = False
            if t + h >= span - 1e-12 * span:
                h, last = span - t, True
            c = sc.GAMMA * h
            x = self.x
            bnd = [x.min(), x.max()] + held
            wide = 0.25 * (max(bnd) - min(bnd)) + atol
            box = (min(bnd) - wide, max(bnd) + wide)
            mode, l0, l1, l2 = sc.predictor_weights(n_acc, False, h_old, c)
            guess = x.copy() if mode == 0 else x + l2 * (x - x_old) if mode == 1 else l0 * x_old + l1 * x1_old + l2 * x
            m_n = self._gas
            r1 = self._newton(guess, m_n, c, box, *tol)
            r2 = None
            if r1 is not None:
                x_1, f_1, s_1 = r1
                r2 = self._newton(x + (x_1 - x) / sc.GAMMA, m_n + sc.B1 * h * f_1, c, box, *tol)
            if r2 is None:
                self.x, self._gas, self._gas_lo, self._inflow = saved
                raise RuntimeError(f"NetworkStepper: Newton failed at t = {self.t + t:g} s (step {h:g} s)")
            x_2, f_2, s_2 = r2
            self.counters[sc.N_STEPS] += 1
            self._inflow = list(sc.dd_add(self._inflow[0], self._inflow[1], h * (sc.B1 * s_1 + sc.B2 * s_2)))
            inc = h * (sc.B1 * f_1 + sc.B2 * f_2)  # compensated: the rounding error goes to _gas_lo
            s = m_n + inc
            bp = s - m_n
            self._gas_lo = self._gas_lo + ((m_n - (s - bp)) + (inc - bp))
            self._gas = s
            x_old, x1_old, h_old, n_acc = x.copy(), x_1, h, n_acc + 1
            self.x = x_2
            t = span if last else t + h
        self.t += span
        return self

    # --- read-outs ---------------------------------------------------------------------
    def channel_pressure(self, name: str) -> np.ndarray:
        """Cell pressures (Pa gauge) of the channel ``name``."""
        for c in self.channels:
            if c["name"] == name:
                return self.x[c["lo"]:c["lo"] + c["n"]].copy()
        raise ParameterError(f"NetworkStepper: no channel named {name!r}")

    def node_pressure(self, name: str) -> float:
        """Pressure (Pa gauge) of a node (free or held)."""
        k = self.node_index[name]
        return float(self.x[k] if k < self.n_unknowns else self.held_p[k - self.n_unknowns])

    def node_flows(self) -> dict:
        """Net flow (Pa m^3/s) out of each held node into the network at the current state."""
        n = self.n_unknowns
        ia, ib, F, _, _ = self._faces(self.x)
        f = np.zeros(n + len(self.held_p))
        np.add.at(f, ia, -F)
        np.add.at(f, ib, F)
        return {name: -float(f[n + j]) for j, name in enumerate(self.held_nodes)}

    def total_gas(self) -> float:
        """Gas in the network (cells and free nodes), Pa m^3: the carried state."""
        return math.fsum(self._gas) + math.fsum(self._gas_lo)

    def source_inflow(self) -> float:
        """Gas the held nodes (sources, atmosphere) have passed into the network, Pa m^3."""
        return self._inflow[0] + self._inflow[1]

    def mass_balance_error(self) -> float:
        """(gas now - gas at the start - source inflow) / gas at the start."""
        return (self.total_gas() - self._gas0 - self.source_inflow()) / self._gas0

    def gas_consistency_error(self) -> float:
        """Largest |m(x) - carried gas| / carried gas (Newton's tolerance, not mass loss)."""
        return float(np.max(np.abs(self._masses(self.x)[0] - self._gas) / self._gas))

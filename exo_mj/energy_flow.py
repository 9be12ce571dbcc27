"""Where the pump's energy goes: the energy ledger of a run grouped into the flows a designer reads, and their
Sankey diagram (``plots/energy_flow.png``).

The ledger (``summary.json: energy_ledger_J``, closed to round-off by the integrators) splits the pump's hydraulic
energy into useful work on the rods (the positive part: rods driving their loads), throttling at the four
metering edges of each valve (meter-in P->A, P->B; meter-out A->T, B->T), the pilot stages, leakage, the make-up
check valves that feed chambers from the return line, the cylinder-port relief valves that vent chambers into it,
the relief valve, the pump regulator, an external test-bench flow and the change of compression energy. Where the
load does work on the rods (a body being lowered, a load pushing a retreating rod: the negative part of the rod
power), that work is an inflow beside the pump's; it too is throttled.
"""

from __future__ import annotations

#: flow name -> (label, ledger keys summed), in the diagram's order from top to bottom.
OUTFLOWS = {
    "useful_work": ("useful work (rods driving the load)", ("useful_work_positive",)),
    "load_work": ("work of the load on the rods", ("useful_work", "-useful_work_positive")),
    "meter_in": ("meter-in throttling (P->A, P->B)", ("throttling_PA", "throttling_PB")),
    "meter_out": ("meter-out throttling (A->T, B->T)", ("throttling_AT", "throttling_BT")),
    "pilot": ("pilot stages", ("pilot_loss",)),
    "leakage": ("leakage", ("leakage_loss",)),
    "makeup": ("make-up check valves", ("makeup_loss",)),
    "port_relief": ("cylinder-port relief valves", ("port_relief_loss",)),
    "relief": ("relief valve", ("relief_loss",)),
    "regulator": ("pump regulator", ("regulator_loss",)),
    "compression": ("compression storage", ("compression_storage",)),
    "external": ("test-bench flow", ("external_flow_load",)),
}


def energy_flows(ledger):
    """Signed energy per flow (J) from a ledger dict (summary.json ``energy_ledger_J``); their sum equals
    ``pump_energy`` to the ledger's residual. Returns {flow: J} in :data:`OUTFLOWS` order."""
    def value(key):  # a ledger written before an item existed lacks it (0)
        return -ledger.get(key[1:], 0.0) if key.startswith("-") else ledger.get(key, 0.0)

    return {name: float(sum(value(k) for k in keys)) for name, (_, keys) in OUTFLOWS.items()}


def shares(ledger):
    """Each flow as a fraction of the pump energy (negative where energy flows in, e.g. net work done by the
    body). Returns {flow: fraction}; empty if the pump delivered no energy."""
    pump = float(ledger["pump_energy"])
    if not pump > 0.0:
        return {}
    return {name: e / pump for name, e in energy_flows(ledger).items()}


def sankey_figure(ledger, title, min_share=0.002):
    """A matplotlib Figure: the pump's energy (left) splitting into the flows of :data:`OUTFLOWS`, each labelled
    with its energy (kJ) and share (%). Flows below ``min_share`` of the pump energy are merged into "other";
    flows into the oil (negative) enter from the left beside the pump. None if the pump delivered no energy."""
    import matplotlib.pyplot as plt
    from matplotlib.sankey import Sankey

    pump = float(ledger["pump_energy"])
    if not pump > 0.0:
        return None
    flows, labels = [1.0], [f"pump\n{pump / 1e3:.2f} kJ"]
    other = 0.0
    for name, e in energy_flows(ledger).items():
        s = e / pump
        if abs(s) < min_share:
            other += s
            continue
        label = OUTFLOWS[name][0] if s > 0 else f"{OUTFLOWS[name][0]} (into the oil)"
        flows.append(-s)
        labels.append(f"{label}\n{abs(e) / 1e3:.2f} kJ, {100 * abs(s):.1f} %")
    if abs(other) > 1e-12:
        flows.append(-other)
        labels.append(f"other\n{100 * other:.2f} %")
    n_out = sum(1 for f in flows[1:] if f < 0)
    orientations = [0]
    k = 0
    for f in flows[1:]:
        if f < 0:  # outflows fan out to the right: the largest straight on, the others up and down
            orientations.append(0 if k == 0 else (1 if k % 2 else -1))
            k += 1
        else:
            orientations.append(1)
    fig, ax = plt.subplots(figsize=(10, 6.5), layout="constrained")
    ax.axis("off")
    ax.set_title(title)
    sk = Sankey(ax=ax, unit=None, scale=1.0, gap=0.35, shoulder=0.03, head_angle=110, margin=0.4,
                offset=0.25, format="")
    sk.add(flows=flows, labels=labels, orientations=orientations,
           pathlengths=[0.4] + [0.35 + 0.12 * (i % 3) for i in range(len(flows) - 1)], facecolor="#8fb3d9")
    diagrams = sk.finish()
    ax.set_adjustable("box")  # keep Sankey's equal aspect by the box, not by overriding the limits it set
    for text in diagrams[0].texts:
        text.set_fontsize(8)
    ax.text(0.0, -0.02, f"{n_out} outflows; shares of the pump energy; ledger residual "
            f"{100 * ledger.get('relative_residual', 0.0):.1e} %", transform=ax.transAxes, fontsize=8)
    return fig

"""Write ``notebooks/01_paper_design.ipynb`` ... ``05_interactive.ipynb`` from the plain cells below.

The notebooks' source lives here, so a reviewer reads Python, not JSON. They are stored without outputs.
Executed as stored, they read the designs in ``docs/designs/`` (written by ``qftopt solve`` and
``python -m qftopt.studies.variants``) and certify them again; with ``QFTOPT_NOTEBOOK_SOLVE=1`` in the environment,
02 solves every variant and the front afresh (about 20 minutes on 2 cores) and 05 clicks its Polish and Solve
buttons. Usage::

    python notebooks/build_notebooks.py             # (re)write the five notebooks
    python notebooks/build_notebooks.py --execute   # ... then run them with nbclient and print their text output
    python notebooks/build_notebooks.py --execute 05_interactive   # one of them
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent

SETUP_BODY = """\
# the repository: above the working folder (a clone), else where an editable install of qftopt lives
ROOT = next(p for p in [Path.cwd(), *Path.cwd().parents, Path(qftopt.__file__).resolve().parents[1]]
            if (p / "problems" / "pump_actuator.toml").is_file())
PUMP = ROOT / "problems" / "pump_actuator.toml"
DESIGNS = ROOT / "docs" / "designs"
STUDIES = DESIGNS / "studies"
SOLVE = os.environ.get("QFTOPT_NOTEBOOK_SOLVE") == "1"  # re-run the syntheses instead of reading stored designs"""


def setup(std: tuple = (), third: tuple = (), local: tuple = ()) -> str:
    """The first code cell's imports (sorted as ruff's isort wants them) and the common constants."""
    def block(lines):
        return sorted(x for x in lines if x.startswith("import ")) + sorted(x for x in lines if x.startswith("from "))

    blocks = [block(["import json", "import os", "from pathlib import Path", *std]), block(third),
              block(["import qftopt", *local])]
    return "\n\n".join("\n".join(b) for b in blocks if b) + "\n\n" + SETUP_BODY


NB01: list[tuple[str, str]] = [
    ("md", """\
# 01 The paper's design, checked, repaired and optimised

**Question: does the hand-shaped design of the paper (eqs. 27 and 29) meet the paper's own specifications
(22), (25) and (26) over the whole plant family of Table 1? Where does it fail, and what do a minimally
repaired design and qftopt's optimised design change?**

The problem is `problems/pump_actuator.toml`: the four quadrant models P1-P4 of the pump-controlled
actuator, the sensor H = 1/(0.025 s + 1), tracking (22) between T_L and T_U, robust stability (25)
|L/(1+L)| <= 1.6 and sensitivity (26) |1/(1+L)| <= 1.8, with L = G P H. Three designs are read from files:
the paper's (the problem's `[reference]`), the repaired one (`qftopt solve` with
`minimize = "nearest_reference"`, stored in `docs/designs/pump_actuator_repaired.json`) and the optimised one
(`qftopt solve problems/pump_actuator.toml`, `docs/designs/pump_actuator.json`). Every number below is
computed here by the certificate, not read from the files."""),
    ("code", setup(third=("import numpy as np", "from IPython.display import Image, display"),
                   local=("from qftopt.studies.reports import format_report",)) + """

problem = qftopt.load_problem(PUMP)
designs = {
    "paper": qftopt.reference_design(problem),
    "repaired": qftopt.load_design(DESIGNS / "pump_actuator_repaired.json"),
    "optimised": qftopt.load_design(DESIGNS / "pump_actuator.json"),
}
for name, d in designs.items():
    print(f"{name:>9}: G(s) = {d.controller.describe()}\\n{'':>11}F(s) = {d.prefilter.describe()}")"""),
    ("md", """\
## Templates and QFT bounds

The templates are the plant family's frequency responses at each design frequency on the Nichols chart;
the bounds are where the nominal loop may not go if every spec is to hold for every plant. The paper's loop
is drawn on them (the same figures as `qftopt plot`)."""),
    ("code", """\
from qftopt.qft import bounds as qft
from qftopt.qft import family as fam
from qftopt.studies import plots
from qftopt.studies.figures import figure_frequencies

w_fig = figure_frequencies(problem, None)  # the 8 frequencies of qftopt plot
family = fam.build(problem)
bounds = qft.compute_bounds(problem, family, w_fig, phase_step=5.0)
dense = np.geomspace(w_fig[0] / 10, w_fig[-1] * 10, 1500)
P0 = family.response(dense, rows=np.array([family.nominal]))[0]
fig, axes = plots.new_figure(1, 2, size=(7.5, 6.0))
plots.plot_templates(axes[0][0], qft.templates(family, w_fig), f"templates of {family.size} plants", family=family)
plots.plot_bounds(axes[0][1], bounds.combined, (dense, designs["paper"].controller.freqresp(dense) * P0
                                                * problem.sensor_response(dense)),
                  title="intersected bounds and the paper's nominal loop", loop_label="L0 = G P0 H")
display(Image(filename=str(plots.save(fig, "01_bounds.png"))))"""),
    ("md", """\
## The certificate of each design

`qftopt.certify` evaluates every plant of the check family at 4000 frequencies, refines between grid
points, searches the parameter box between grid plants and computes every closed-loop pole. `worst` is
the largest value over the family (for tracking, the largest excess over T_U or under T_L in dB), `where`
the plant, its parameters and the frequency."""),
    ("code", """\
reports = {name: qftopt.certify(problem, d) for name, d in designs.items()}
for name, rep in reports.items():
    print(format_report(rep, f"--- {name} ---"))
    print()"""),
    ("md", """\
## Side by side: the paper's design against the optimised one

The comparison of `qftopt compare`: margins of every spec, the gain k_hf = lim s^2 G(s), |G(jw)| at four
frequencies (100 rad/s is where the sensor noise reaches the motor), the crossover range over the
family and the peak of the noise-to-control gain |G H/(1+L)|."""),
    ("code", """\
from qftopt.studies.compare import format_comparison

cmp = qftopt.compare(problem, designs["optimised"], against=designs["paper"])
print(format_comparison(cmp))"""),
    ("md", """\
## Reading it

* The paper's design meets (22) and (25) but not (26): the `where` column names the plant and frequency
  of the worst sensitivity peak. The repaired design moves the gain, zero and poles by a few per cent
  and is certified; it keeps the paper's gain at 100 rad/s.
* The optimised design is certified and has far less controller gain at 100 rad/s, but about half the
  integrator gain (compare |G(j1)|): it rejects the load force more slowly. `02_tradeoffs.ipynb` puts
  that trade-off on a Pareto front, and `03_time_domain.ipynb` shows it in the step tests."""),
    ("code", """\
summary = {name: {"certified": rep.ok, "controller": {"num": designs[name].controller.num.tolist(),
                                                      "den": designs[name].controller.den.tolist()},
                  "specs": {r.name: r.worst for r in rep.specs}} for name, rep in reports.items()}
print(json.dumps(summary))"""),
]

NB02: list[tuple[str, str]] = [
    ("md", """\
# 02 Trade-offs: what each specification and choice costs in noise gain

**Question: how much controller gain at 100 rad/s, |G(j100)|, does each requirement of the pump problem
cost: the sensitivity bound (26), the prefilter's high-frequency bound `max_hf_gain`, the sensor lag,
the range of the moving mass, and the controller order? And is the certified design better than the
paper's at equal load-force rejection?**

Each study changes one field of `problems/pump_actuator.toml` with `Problem.replace_fields` (validated as
the file would be). As stored, the notebook reads each variant's design from `docs/designs/studies/`
(written by `python -m qftopt.studies.variants`) and certifies it again here against its variant; a variant that
had no certified design shows its status and binding spec. Set `QFTOPT_NOTEBOOK_SOLVE=1` to solve every
variant and the front afresh instead (`qftopt.studies.variants.solve_variant`, 2 starts each, and `qftopt pareto`:
about 20 minutes on 2 cores)."""),
    ("code", setup(std=("import csv", "import tempfile"),
                   third=("import numpy as np", "from IPython.display import Image, display"),
                   local=("from qftopt import cli", "from qftopt.studies import pareto as pt", "from qftopt.studies import plots",
                          "from qftopt.studies import variants as studies",
                          "from qftopt.studies.metrics import gain_db", "from qftopt.studies.sweep import design_of")) + """

base = qftopt.load_problem(PUMP)
HF = base.high_frequency  # 100 rad/s


def result(fields):
    \"\"\"(stored or fresh result dict, design or None) of one variant.\"\"\"
    if SOLVE:
        data = studies.solve_variant(base, fields)
        return data, (qftopt.Design.from_control(*_control(data)) if "controller" in data else None)
    return studies.load(fields, STUDIES)


def _control(data):
    import control

    return (control.tf(data["controller"]["num"], data["controller"]["den"]),
            control.tf(data["prefilter"]["num"], data["prefilter"]["den"]))


_evaluated = {}


def evaluate(fields, design):
    \"\"\"Certificate and figures of merit of ``design`` on the variant ``fields`` of the problem (once per variant).\"\"\"
    key = (studies.key(fields), tuple(design.controller.num), tuple(design.prefilter.num))
    if key not in _evaluated:
        report = qftopt.certify(base.replace_fields(fields), design)
        _evaluated[key] = {
            "certified": report.ok, "gain_hf_db": gain_db(design, HF),
            "k_hf_db": 20 * np.log10(abs(design.controller.gain)), "specs": {r.name: r.worst for r in report.specs},
            "active": [r.name for r in report.specs if r.margin_db < 0.05],
            "controller": {"num": design.controller.num.tolist(), "den": design.controller.den.tolist()},
            "describe": design.controller.describe()}
    return dict(_evaluated[key])"""),
    ("md", """\
## Five studies

One table per study: the certified |G(j100)| and k_hf = lim s^r G(s) (r the relative degree), and the
specs met with less than 0.05 dB to spare (the binding ones)."""),
    ("code", """\
tables, found = {}, {}  # (study, label) and variant key -> the certified design
for study, variants in studies.STUDIES.items():
    print(f"--- {study} ---")
    print(f"{'variant':<34} {'status':<14} {'|G(j100)|':>10} {'k_hf':>8}  binding")
    rows = []
    for label, fields in variants:
        data, design = result(fields)
        row = {"label": label, "fields": fields, "status": data["status"]}
        if design is not None:
            found[study, label] = found[studies.key(fields)] = design
            row.update(evaluate(fields, design))
            print(f"{label:<34} {'certified' if row['certified'] else 'NOT CERTIFIED':<14} "
                  f"{row['gain_hf_db']:8.2f}dB {row['k_hf_db']:6.2f}dB  {', '.join(row['active'])}")
        else:
            print(f"{label:<34} {data['status']:<14} {'':>10} {'':>8}  {data['binding']}")
        rows.append(row)
    tables[study] = rows
    print()"""),
    ("code", """\
fig, axes = plots.new_figure(1, 5, size=(3.4, 3.8))
lowest = min(r["gain_hf_db"] for rows in tables.values() for r in rows if r.get("certified"))
for ax, (study, rows) in zip(axes[0], tables.items()):
    ok = [r for r in rows if r.get("certified")]
    ax.bar(range(len(ok)), [r["gain_hf_db"] for r in ok], color=["0.6" if not r["fields"] else "tab:blue" for r in ok])
    ax.set_xticks(range(len(ok)), [r["label"].replace(" (", "\\n(") for r in ok], fontsize=7, rotation=20)
    for i, r in enumerate(ok):
        ax.annotate(f"{r['gain_hf_db']:.2f} dB", (i, r["gain_hf_db"]), ha="center", va="top", fontsize=8,
                    xytext=(0, -3), textcoords="offset points")
    ax.set_ylim(lowest - 4, 0)
    ax.set_title(study)
    ax.grid(True, axis="y", alpha=0.3)
axes[0][0].set_ylabel(f"certified |G(j{HF:g})| (dB)")
fig.suptitle("Pump actuator: controller gain at 100 rad/s of each certified variant (lower is quieter; grey: the file)")
display(Image(filename=str(plots.save(fig, "02_studies.png"))))"""),
    ("md", """\
## A check of the search

Removing a bound only enlarges the feasible set, so the best design without the prefilter's bound can be no
worse than the best design with F(inf) <= 2. Each variant is a local search (2 starts), so this can fail:
here every design of the prefilter study is certified against the looser variants too, and the best
certified design of each variant is reported."""),
    ("code", """\
pref = tables["prefilter"]
best = {}
for i, r in enumerate(pref):
    for other in pref[:i]:  # the variants before are tighter; only a quieter one can show a miss
        if other.get("certified") and (not r.get("certified") or other["gain_hf_db"] < r["gain_hf_db"]):
            d = found["prefilter", other["label"]]
            if qftopt.certify(base.replace_fields(r["fields"]), d).ok and (
                    not r.get("certified") or other["gain_hf_db"] < best.get(r["label"], r["gain_hf_db"])):
                best[r["label"]] = other["gain_hf_db"]
for r in pref:
    own = f"{r['gain_hf_db']:.2f} dB" if r.get("certified") else r["status"]
    extra = (f"; the design of a tighter variant is certified here too, at {best[r['label']]:.2f} dB: the search "
             "missed it") if r["label"] in best else ""
    print(f"{r['label']:<28} own search {own}{extra}")"""),
    ("md", """\
## The paper's design on the sensitivity axis

The paper's design fails (26) at 1.8, so it is placed at the tightest sensitivity bound it meets, its own
peak rounded up, and certified against that variant."""),
    ("code", """\
paper = qftopt.reference_design(base)
paper_report = qftopt.certify(base, paper)
(paper_sens,) = [r for r in paper_report.specs if r.kind == "sensitivity"]
paper_bound = float(np.ceil(paper_sens.worst * 1e4) / 1e4)
paper_row = evaluate({"specs[2].bound": paper_bound}, paper)
paper_row["bound"] = paper_bound
print(f"paper: sensitivity peak {paper_sens.worst:.4f} (bound 1.8: {'met' if paper_sens.ok else 'VIOLATED'}); "
      f"certified at M_s = {paper_bound}: {paper_row['certified']}; |G(j100)| = {paper_row['gain_hf_db']:.2f} dB")"""),
    ("md", """\
## The Pareto front: noise gain against load-force rejection

The epsilon-constraint method of `qftopt pareto`: a `disturbance` spec |P_d/(1+L)| <= eps for w <= 0.5 rad/s
(P_d, the load-force-to-velocity paths of the problem file) is added, eps is swept, and |G(j100)| is
minimised at each eps. The stored front is the output of

    qftopt pareto problems/pump_actuator.toml --minimize gain_at:100 --versus disturbance:0.5 --points 6 --jobs 2

(its certified designs are in `docs/designs/studies/front_*.json`); here each is certified again against
its own eps. The paper's design and the unconstrained optimum are drawn on the same axes: a point left of
the paper's star rejects the load force better, a point below it is quieter."""),
    ("code", """\
aug, k, _ = pt.versus_problem(base, "disturbance:0.5")
label = aug.specs[k].label
path = f"specs[{k}].bound"
if SOLVE:
    front_csv = Path(tempfile.mkdtemp()) / "front.csv"
    cli.main(["pareto", str(PUMP), "--versus", "disturbance:0.5", "--points", "6", "--jobs", "2", "-o", str(front_csv)])
    with front_csv.open() as fh:
        stored = [(float(r[path]), design_of(r), r["status"], r["binding"]) for r in csv.DictReader(fh)]
else:
    stored = studies.load_front(STUDIES)
front_rows = []
for eps, design, status, binding in stored:
    if design is None:
        front_rows.append({path: eps, "status": status, "binding": binding})
        continue
    problem = aug.replace(path, eps)
    rep = qftopt.certify(problem, design)
    front_rows.append({path: eps, "status": rep.status,
                       f"worst:{label}": rep.specs[k].worst, "gain_hf_db": pt.objective_db(design, HF, "gain_at"),
                       "k_hf_db": 20 * np.log10(abs(design.controller.gain)),
                       "controller": {"num": design.controller.num.tolist(), "den": design.controller.den.tolist()}})
free_design = found["base"]  # the file's problem, solved as the studies were
anchors = [pt.Anchor("qftopt without the bound", pt.objective_db(free_design, HF, "gain_at"),
                     pt.spec_value(aug, k, free_design)[0], qftopt.certify(base, free_design).status),
           pt.Anchor("paper, eqs. (27), (29)", pt.objective_db(paper, HF, "gain_at"), pt.spec_value(aug, k, paper)[0],
                     paper_report.status, " (violates sensitivity (26))" if not paper_report.ok else "", reference=True)]
print(f"{'eps':>10} {'status':>12} {'worst':>10} {'|G(j100)|':>10}")
for r in front_rows:
    if r["status"] in ("proved", "verified"):
        print(f"{r[path]:10.4g} {r['status']:>12} {r[f'worst:{label}']:10.4g} {r['gain_hf_db']:8.2f}dB")
    else:
        print(f"{r[path]:10.4g} {r['status']:>12}  {r.get('binding', '')}")
for a in anchors:
    print(f"{a.name}: worst {a.value:.4g}, |G(j100)| = {a.objective_db:.2f} dB, {a.status}{a.note}")
display(Image(filename=str(pt.plot(aug, label, HF, front_rows, path, anchors, "02_front.png", " (m/(s N))"))))"""),
    ("md", """\
## What a QFT engineer reads from it

* **Robustness costs noise gain, up to a point.** Tightening (26) raises |G(j100)|; loosening it gains
  little once the tracking band (22) is what binds (the `binding` column).
* **The prefilter bound matters for the loop too.** Without `max_hf_gain` the optimiser is free to make
  the prefilter kick the set point, and the controller can roll off earlier.
* **Sensor lag** takes phase near crossover that the controller has to give back with gain: a slower
  sensor costs noise gain. The **moving mass** range hardly matters here: m_rod enters the plants through
  the hydraulic resonance, far above the crossover.
* **Controller order.** A third pole alone gives the base design back (it is not what limits the design);
  a second zero with it lets the loop roll off faster, and that richer structure is markedly quieter.
* **The search is local.** The check above shows a looser problem whose own search found a worse design
  than a tighter variant's; the tables are upper estimates of the achievable |G(j100)|.
* **At equal load rejection** (the front at the paper's eps), the certified design's advantage over the
  paper's in |G(j100)| is much smaller than at the unconstrained optimum: most of the unconstrained
  design's noise advantage is bought with load-force rejection. It also meets (26), which the paper's does
  not.
* Each point is certified (feasible) but not proven optimal."""),
    ("code", """\
summary = {"tables": tables, "paper": paper_row, "front": front_rows, "front_path": path, "front_label": label,
           "anchors": [a.__dict__ for a in anchors], "frequency": HF, "solved_here": SOLVE}
print(json.dumps(summary))"""),
]

NB03: list[tuple[str, str]] = [
    ("md", """\
# 03 Time domain: the paper's step tests on the nonlinear actuator

**Question: how do the paper's design, qftopt's unconstrained optimum and the front's design at the
paper's load-force rejection behave in the paper's velocity step test, on the nonlinear four-quadrant
model of the actuator?**

`qftopt simulate` runs +v then -v velocity steps against the backhoe load (eq. 20) on a nonlinear model of
the Figure 2 circuit (servomotor saturation, chamber pressures, valve switchings, a 1 kHz loop with the
encoder regression, Tustin G and F). Here: 70 mm/s steps with load masses 0 and 163 kg, each a 6.5 s
run. The frequency-domain tracking spec (22) does not imply the step envelope, for any design."""),
    ("code", setup(std=("import contextlib", "import io"), third=("from IPython.display import Image, display",),
                   local=("from qftopt import cli", "from qftopt.studies import pareto as pt",
                          "from qftopt.studies import variants as studies"))
     + """

problem = qftopt.load_problem(PUMP)
aug, k, _ = pt.versus_problem(problem, "disturbance:0.5")
paper_value = pt.spec_value(aug, k, qftopt.reference_design(problem))[0]  # the paper's load-force rejection
front = [(eps, d) for eps, d, status, _ in studies.load_front(STUDIES) if d is not None]
at_paper = max((p for p in front if p[0] <= paper_value), key=lambda p: p[0], default=None)
candidates = {"paper": "reference", "qftopt, no load-rejection bound": str(DESIGNS / "studies" / "base.json")}
if at_paper is not None:
    Path("front_design.json").write_text(json.dumps(at_paper[1].to_dict()))
    candidates["qftopt, front at the paper's load rejection"] = "front_design.json"
print(f"the paper's worst |Pd/(1+L)| below 0.5 rad/s: {paper_value:.4g}; front point used: eps = "
      f"{at_paper[0] if at_paper else None}")"""),
    ("code", """\
results = {}
for name, design in candidates.items():
    for mass in (0, 163):
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            code = cli.main(["simulate", str(PUMP), "--design", design, "--load-mass", str(mass), "--steps", "70",
                             "--json"] + (["--out", "."] if mass == 163 else []))
        assert code == 0
        results[(name, mass)] = json.loads(out.getvalue())
print(f"{'design':<46} {'m_L':>5} {'in envelope':>12} {'peak |u|':>9} {'RMS error':>10} {'switchings':>10}")
for (name, mass), m in results.items():
    print(f"{name:<46} {mass:>4}kg {100 * m['time_within_envelope']:11.1f}% {m['peak_control']:8.3f}V "
          f"{1e3 * m['rms_velocity_error']:8.2f}mm/s {m['valve_switchings']:>10}")"""),
    ("code", """\
for (name, mass), m in results.items():
    for f in m.get("figures", []):
        print(name, mass, "kg")
        display(Image(filename=f))"""),
    ("md", """\
## Reading it

The paper's design has about twice the integrator gain of the unconstrained optimum, so it recovers faster
from the valve switchings and the load. The front's design at the paper's load rejection has that gain
back: compare its rows with the paper's, for a design that is certified (it meets (26)) and has less
controller gain at 100 rad/s. The frequency-domain tracking spec (22) and the step envelope measure
different things, for every design."""),
    ("code", """\
print(json.dumps({f"{n} @ {m} kg": {k: v for k, v in r.items() if k != "figures"} for (n, m), r in results.items()}))"""),
]

MOTOR = '''\
name = "dc_motor"
description = "Position loop of a DC motor: P = k/(s (tau s + 1)), gain and time constant uncertain"

[parameters]
k   = { min = 0.5, max = 2.0, spacing = "log" }      # rad/(V s)
tau = { min = 0.05, max = 0.2, spacing = "log" }     # s

[[plants]]
name = "motor"
tf = "k / (s*(tau*s + 1))"

[grid]
design = { min = 0.1, max = 200, points = 20 }
parameter_points = 5

[[specs]]
kind = "stability"
name = "peak |T| <= 1.3"
bound = 1.3

[[specs]]
kind = "sensitivity"
name = "peak |S| <= 2"
bound = 2.0

[[specs]]
kind = "input_disturbance"
name = "load rejection below 1 rad/s"
bound = 0.05
max_frequency = 1.0

[controller]
real_zeros = 1
real_poles = 2
box = [0.01, 1000]

[objective]
minimize = "hf_gain"
high_frequency = 100
'''

NB04: list[tuple[str, str]] = [
    ("md", """\
# 04 A new problem from scratch

**Question: how does a user who has only a plant model with uncertain parameters and a few requirements
get a certified controller, read its certificate, and put it on a 1 kHz controller?**

The plant is a DC motor's position loop, P = k/(s (tau s + 1)), with the gain k in [0.5, 2] and the time
constant tau in [0.05, 0.2] s. The requirements: robust stability |T| <= 1.3 and sensitivity |S| <= 2 for
every plant, and an input-disturbance rejection |P/(1+L)| <= 0.05 below 1 rad/s. The controller is a
lead-lag (one real zero, two real poles); the objective is the high-frequency gain. There is no
reference design: the synthesis starts from the specifications."""),
    ("code", setup(third=("import numpy as np",), local=("from qftopt.studies.reports import format_report",)) + """

MOTOR = '''""" + MOTOR + """'''
Path("motor.toml").write_text(MOTOR)
problem = qftopt.load_problem("motor.toml")
print(problem.name, "-", len(problem.parameters), "uncertain parameters,", len(problem.specs), "specs")"""),
    ("md", """\
## Solve

One start from the global stage (the bounds-first loop shaping), then the exchange loop of NLP solves and
dense screens, and the independent certificate."""),
    ("code", """\
sol = qftopt.solve(problem, starts=1, jobs=1)
print(sol.status)
print("G(s) =", sol.design.controller.describe())"""),
    ("md", """\
## Read the certificate

For every spec: the worst value over the plant box, the bound, the margin in dB and where the worst is
(which plant, which parameters, which frequency). The closed-loop poles of every plant are computed too."""),
    ("code", """\
report = qftopt.certify(problem, sol.design)
print(format_report(report, "dc_motor: the certified design"))"""),
    ("md", """\
## Try a variant

What does a tighter |T| bound cost? `Problem.replace` re-validates the changed problem like a file."""),
    ("code", """\
tighter = problem.replace("specs[0].bound", 1.2)
sol2 = qftopt.solve(tighter, starts=1, jobs=1, initial=sol.design)
k_db = lambda d: 20 * np.log10(abs(d.controller.gain))
print(f"|T| <= 1.3: {sol.status}, k_hf = {k_db(sol.design):.2f} dB")
print(f"|T| <= 1.2: {sol2.status}" + (f", k_hf = {k_db(sol2.design):.2f} dB" if sol2.ok else f"; binding {sol2.binding}"))"""),
    ("md", """\
## Export the controller

Tustin at 1 kHz, prewarped at the crossover region (here 10 rad/s): coefficients in powers of z^-1 and
second-order sections (`qftopt export design.json --ts 0.001 --prewarp 10 --format json|c` does the same
from a DESIGN.json). `Design.to_control()` gives python-control objects for anything else."""),
    ("code", """\
from qftopt.studies.export import export_c, export_dict

exported = export_dict(sol.design, 0.001, prewarp=10.0)
Path("motor_controller.h").write_text(export_c(sol.design, 0.001, prewarp=10.0))
print("G(z) num:", np.round(exported["controller"]["num"], 8))
print("G(z) den:", np.round(exported["controller"]["den"], 8))
print(Path("motor_controller.h").read_text()[:900])
G, F = sol.design.to_control()
print(G)"""),
    ("code", """\
print(json.dumps({"status": sol.status, "controller": {"num": sol.design.controller.num.tolist(),
                                                      "den": sol.design.controller.den.tolist()},
                  "bounds": {r.name: r.bound for r in report.specs}, "certified": report.ok,
                  "exported": exported, "tighter": sol2.status}))"""),
]

NB05: list[tuple[str, str]] = [
    ("md", """\
# 05 Shaping the loop and moving the specifications, live

**Question: where does the paper's loop sit against the QFT bounds of the pump, what does a move of one
corner of G cost in margin, and what does a tighter or looser specification cost in controller gain?**

Two panels (ipywidgets, the `notebook` extra). *Shape*: sliders for the controller's Bode gain, its zero and
poles, and the prefilter's corners and damping (the structure's own parameters, log scale). The QFT bounds
and the plant responses of the family's vertices (every parameter at its minimum or maximum, and each
model's nominal point) are computed once; a move redraws the nominal loop on the Nichols chart and
certifies the design over the vertices with the certificate's own code (grid scan, refinement between grid
frequencies, closed-loop poles). *Check* runs the full certificate (`qftopt check`: 1948 plants, the box
search), *Prove* the interval proof, *Polish* one NLP start from the slider point. *Specify*: sliders for
problem fields; *Solve* warm-starts from the nearest stored design of `docs/designs/studies/` and puts the
new design on the trade-off plane beside the stored ones. As stored, the notebook moves one slider and
clicks *Check* by script; with `QFTOPT_NOTEBOOK_SOLVE=1` it also clicks *Polish* and *Solve* (about a minute
each on 2 cores)."""),
    ("code", setup(third=("from IPython.display import Image, display",),
                   local=("from qftopt.studies import interactive, panels, specify",)) + """

problem = qftopt.load_problem(PUMP)
paper = qftopt.reference_design(problem)
shaper = interactive.Shaper(problem, paper, progress=print)
print(f"computed once in {shaper.setup_seconds:.1f} s: {len(shaper.bounds.combined)} bounds, "
      f"{shaper.family.size} vertex plants")"""),
    ("md", """\
## Shape

The chart shows the intersected bounds (one colour per frequency), the nominal loop L0 = G P0 H and L0 at
each bound's frequency (a large red-edged marker: inside its bound). Beside it: every spec's worst value
over the vertices, its margin in dB and where, and the closed-loop stability of the vertex plants."""),
    ("code", """\
shape = panels.shape_panel(shaper)
display(shape["widget"])
at_paper = shape["state"]["snapshot"]
print("\\n".join(at_paper.lines()))
display(Image(data=shaper.render(at_paper)))"""),
    ("md", """\
A move as a script makes it: the controller's gain up by 30 %. Then back to the paper's gain, and the full
certificate by the *Check* button: at the paper's design its worst values are those of the vertex check
(the worst plants of this family are vertices)."""),
    ("code", """\
gain = shape["sliders"]["G.log_gain"]
k_paper = gain.value
gain.value = 1.3 * k_paper
moved = shape["state"]["snapshot"]
print(f"G(s) = {moved.design.controller.describe()}")
print("\\n".join(moved.lines()))
display(Image(data=shaper.render(moved)))
gain.value = k_paper
shape["buttons"]["check"].click()
check = shape["state"]["report"]
for v, c in zip(shape["state"]["snapshot"].report.specs, check.specs):
    print(f"{v.name:<18} vertices {v.worst:.12g}   qftopt check {c.worst:.12g}")
if SOLVE:
    shape["buttons"]["polish"].click()"""),
    ("md", """\
## Specify

Each stored design of `docs/designs/studies/` (the variants of `02_tradeoffs.ipynb` and its front) is placed
at its worst load-force transfer |P_d/(1+L)| below 0.5 rad/s over the vertices of its own problem variant,
against its controller gain at 100 rad/s. *Solve* takes the sliders' fields, starts from the stored variant
nearest to them, and adds the new point."""),
    ("code", """\
specifier = specify.Specifier(problem, specify.stored_designs(STUDIES), versus="disturbance:0.5")
spec_panel = panels.specify_panel(specifier, ["specs[2].bound", "sensor.tf", "prefilter.max_hf_gain",
                                           "parameters.m_rod.max"])
display(spec_panel["widget"])
display(Image(data=panels.png(specifier.figure())))
if SOLVE:
    spec_panel["sliders"]["specs[2].bound"].value = 2.0
    spec_panel["buttons"]["solve"].click()
    display(Image(data=panels.png(specifier.figure(spec_panel["state"]["outcome"].stored))))"""),
    ("code", """\
def coefficients(d):
    return {"num": d.controller.num.tolist(), "den": d.controller.den.tolist()}


def specs(report):
    return {r.name: {"worst": r.worst, "at": r.at} for r in report.specs}


print(json.dumps({
    "paper": {"controller": coefficients(paper), "vertices": specs(at_paper.report), "stable": at_paper.report.stable,
              "n_plants": at_paper.report.n_plants, "check": specs(check)},
    "moved": {"controller": coefficients(moved.design), "vertices": specs(moved.report),
              "stable": moved.report.stable},
    "plane": [{"label": s.label, "kind": s.kind, "fields": s.fields, "x": s.point[0], "y": s.point[1],
               "controller": coefficients(s.design)} for s in specifier.stored],
    "objective_frequency": problem.objective.frequency}))"""),
]

NOTEBOOKS = {"01_paper_design": NB01, "02_tradeoffs": NB02, "03_time_domain": NB03, "04_new_problem": NB04,
             "05_interactive": NB05}


def build(name: str) -> nbformat.NotebookNode:
    """The notebook object (cells without outputs)."""
    nb = new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.metadata["language_info"] = {"name": "python"}
    nb.cells = [new_markdown_cell(src) if kind == "md" else new_code_cell(src) for kind, src in NOTEBOOKS[name]]
    for i, cell in enumerate(nb.cells):
        cell["id"] = f"{name[:2]}-{i:02d}"  # stable ids: rebuilding gives an identical file
    nbformat.validate(nb)
    return nb


def execute(nb: nbformat.NotebookNode, workdir: Path, timeout: int = 600) -> nbformat.NotebookNode:
    """Run ``nb`` with nbclient (kernel python3) in ``workdir``."""
    from nbclient import NotebookClient

    NotebookClient(nb, timeout=timeout, kernel_name="python3", resources={"metadata": {"path": str(workdir)}}).execute()
    return nb


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--execute", action="store_true", help="also run them and print their text output")
    ap.add_argument("names", nargs="*", help="only these notebooks (e.g. 05_interactive); default all")
    args = ap.parse_args()
    for name in args.names or NOTEBOOKS:
        nb = build(name)
        nbformat.write(nb, HERE / f"{name}.ipynb")
        print(f"wrote {HERE / name}.ipynb")
        if args.execute:
            with tempfile.TemporaryDirectory() as tmp:
                done = execute(nb, Path(tmp))
            for cell in done.cells:
                for o in cell.get("outputs", []):
                    if o.get("output_type") == "stream":
                        print(o["text"], end="")


if __name__ == "__main__":
    main()

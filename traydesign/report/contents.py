"""The report's table of contents: :data:`SECTIONS`, every section of the page in order, each a
:class:`.document.Section`, plus the sections that are about the report itself (its first screen,
how it was built).

A new study gets a section by one entry here (its renderer in a section module); a study that has
none is listed under "Other studies" with its own table.
"""

from __future__ import annotations

import platform

from .. import __version__
from . import claims as CL
from . import comparison, robustness
from . import sections_controllers as SC
from . import sections_mujoco as SM
from . import sections_paper as SP
from .document import Context, Doc, Section, data_link, study_section, walk
from .numbers import fmt_time
from .render import Note, Para, Pre, Table
from .runs import variant_slot

#: the controller comparison
SCOREBOARD = "controllers"
#: the robot waiter's end-to-end demo
WAITER = "waiter"
#: the Monte Carlo robustness study, and its runs in the section's order: under the default
#: uncertainty model, then under the design-point model (the study's ``REPORT_RUNS``)
ROBUSTNESS = "robustness"
ROBUSTNESS_RUNS = (ROBUSTNESS, variant_slot(ROBUSTNESS, "design-point"))
TITLE = "traydesign report: the hanging-tray paper's simulations, reproduced"
#: the paper, as the report cites it
PAPER = ("A. Heins and A. P. Schoellig, \u201cRobotic Nonprehensile Object Transportation with a Hanging "
         "Tray\u201d")
#: how the report names the runs no section is titled after (in the timings table)
NAMES = {"codegen": "Code generation of the controller",
         "conventions": "Effect of each of the authors' sampling choices"}


def intro(doc: Doc, ctx: Context) -> None:
    doc.add(Para(f"{PAPER}, reproduced in simulation and extended: a controller scoreboard, code generation, "
                 "Monte Carlo robustness and a cross-check on a second physics engine. Each number, table and "
                 f"figure below comes from running the simulations of traydesign {__version__}. `index.html` is "
                 "self-contained; `README.md` shows the same content with the figures in `figures/`; `data/` "
                 "holds each study's JSON summary."))
    if ctx.quick:
        doc.add(Note("Quick build (`--quick`): reduced grids for tests and smoke runs. Some claims cannot be "
                     "checked on a reduced grid; run `traydesign report` (or `make report`) for the full one.",
                     "warn"))



def summary_section(doc: Doc, ctx: Context) -> None:
    """What to deploy and whether the paper holds (the first screen, :mod:`.summary`)."""
    for t in ctx.summary.deploy:
        doc.add(Para(t))
    for t in ctx.summary.verdict:
        doc.add(Para(t))
    doc.add(Para("Numbers: `data/summary.json` (each with the file and keys it comes from), "
                 "`data/controllers.json`, `data/robustness.json`, `data/codegen.json`, `data/build.json`."))


def study_title(name: str, title: str | None = None) -> str:
    """The report's name for a study: its section's heading (or label), else the study's own
    ``title`` in the report's wording."""
    known = {s.study: s.label or s.title for s in walk(SECTIONS) if s.study is not None}
    return {**known, **NAMES}.get(name) or CL.pretty(title if title is not None else name)


def build_section(doc: Doc, ctx: Context) -> None:
    """Versions, machine and the one timings table.

    Every measured time of the page is in that table (each study's wall time, then what the
    sections passed to :meth:`.Doc.timing`), so a rebuild that recomputes a result without changing
    it changes only that table and ``data/build.json``; when each result was computed and its cache
    key are in ``data/build.json`` only.  The assembly time is logged, not written.
    """
    doc.add(Para(f"Command: `traydesign report{' --quick' if ctx.quick else ''}` (traydesign {__version__}). "
                 "A study runs again only when its configuration, the package version or the code it depends on "
                 "changes; otherwise its stored result is reused, so the wall times below are those of the run "
                 "that computed each result (for a study run twice, both runs: a Sec. VI study under the exact and "
                 "the paper-code sampling, the robustness study under both uncertainty models). Times depend on "
                 "the machine and its load: they are all in this table (and in `data/build.json`, with when each "
                 "result was computed); every other number of "
                 "the report is a deterministic result of the simulations."))
    rows, total, merged = [], 0.0, {}
    for n, run in ctx.all_runs().items():  # a study and its run under the paper's sampling: one row
        title = study_title(n.split(".", 1)[0], run.title)
        w = None if run.result is None else (run.result.meta.get("wall_s") or 0.0)
        prev = merged.get(title)
        merged[title] = w if prev is None else (prev if w is None else prev + w)
    for title, w in merged.items():
        rows.append([f"{title}: computing its results", "not built" if w is None else fmt_time(w, "s")])
        total += w or 0.0
    rows.append(["all results", fmt_time(total, "s")])
    rows += [[what, fmt_time(sec, unit)] for what, sec, unit in doc.timings]
    doc.add(Table(["measured", "time"], rows, cls="timings", caption="Timings (machine-dependent)"))
    env = ctx.env
    pk = env["packages"]
    doc.add(Table(["package", "version"], [[p, pk[p] or "not installed"] for p in pk]))
    # the kernel build and the memory total vary between runs on one machine: build.json only
    doc.add(Table(["machine", ""], [["Python", env["python"]], ["system", f"{platform.system()} {platform.machine()}"],
                                    ["CPU", env["cpu"]], ["cores", str(env["cores"])]]))


def _own_table(name: str):
    """A study the report has no section for: its module's own table, then its data file."""

    def render(doc: Doc, ctx: Context) -> None:
        try:
            doc.add(Pre(ctx.available[name].table(ctx.result(name).summary)))
        except Exception as exc:
            doc.add(Note(f"table not available ({type(exc).__name__}: {exc})", "warn"))
        doc.add(data_link(name))
    return render


class OtherStudies(Section):
    """The studies no other section shows: those with a section of their own (its ``parts``) first,
    then every other study of the report by name, each with its own table."""

    def parts_in(self, ctx: Context) -> tuple[Section, ...]:
        shown = {n for s in walk(SECTIONS) for n in (s.study, *s.shows) if n is not None}
        rest = [n for n in ctx.runs if n not in shown]
        return self.parts + tuple(Section(study_title(n, ctx.runs[n].title), n, _own_table(n), study=n, level=3)
                                  for n in sorted(rest))


#: every section of the page, in order
SECTIONS: tuple[Section, ...] = (
    Section(TITLE, "top", intro, level=1),
    Section("Summary: what to deploy, and does the paper hold", "summary", summary_section),
    Section("The paper's claims, checked", "claims", SP.claims_section),
    study_section("swing-attenuation", "Swing attenuation with and without LQR (Sec. VI-B)", SP.sec_swing),
    study_section("param-variation", "Robustness to parameter variation (Sec. VI-A)", SP.sec_param),
    study_section("integral-term", "The integral term γ and an off-centre object (Sec. VI-B)", SP.sec_integral),
    study_section("pump-failure", "A failure case: energy pumping (Sec. VI-C)", SP.sec_pump),
    Section("Hardware experiments, simulated (Sec. VII-A)", "hardware", parts=(
        study_section("hardware-profiles", "Motion profiles: velocity response and friction margin",
                      SP.sec_hardware, level=3),
        study_section("hardware-slip", "Object error on a lagging, vibrating base (MuJoCo)", SM.sec_hardware_slip,
                      level=3),
        study_section("liquid-handling", "Liquid handling: slosh and spill", SM.sec_liquid, level=3))),
    Section(comparison.TITLE, comparison.ANCHOR, comparison.section, shows=(comparison.EFFECTS,)),
    Section("Controller scoreboard", "scoreboard",
            lambda doc, ctx: SC.sec_scoreboard(doc, ctx.result(SCOREBOARD), ctx.runner_up), study=SCOREBOARD),
    Section("Code generation of the controller", "codegen", SC.codegen_section),
    Section("The interactive robot waiter (Sec. V, VII-B)", WAITER,
            lambda doc, ctx: SC.sec_waiter(doc, ctx.result(WAITER), ctx.winner), study=WAITER,
            label="The interactive robot waiter"),
    Section("Robustness under uncertainty (Monte Carlo)", ROBUSTNESS,
            lambda doc, ctx: robustness.section(doc, [r for r in map(ctx.result, ROBUSTNESS_RUNS) if r is not None]),
            study=ROBUSTNESS, shows=ROBUSTNESS_RUNS[1:]),
    OtherStudies("Other studies", "other", parts=(
        study_section("fastest-transport", "Fastest non-sliding transport: hanging vs static tray", SC.sec_fastest,
                      level=3),
        study_section("mujoco-crosscheck", "Cross-check on a second physics engine (MuJoCo)", SM.sec_crosscheck,
                      level=3))),
    Section("How this report was built", "build", build_section),
)

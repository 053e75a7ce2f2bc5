"""The report kernel's document model: the page as blocks, the figures drawn into it, and the
sections that fill it.

A :class:`Section` is a heading and a function ``render(doc, ctx)`` that adds blocks to a
:class:`Doc` from the :class:`Context` (every study's result and what the report derived from
them).  The report's sections in page order are :data:`traydesign.report.contents.SECTIONS`; a
section module imports this module, :mod:`.runs`, :mod:`.figures`, :mod:`.render`,
:mod:`.numbers` and :mod:`.claims`, never another section module.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType
from typing import Any, Callable, Mapping, Sequence

from . import figures as F
from .cache import CachedResult
from .render import Block, Fig, Heading, Note, Para
from .runs import StudyRun
from .summary import Summary


class Doc:
    """Blocks plus the figures drawn so far (numbered in order of appearance)."""

    def __init__(self):
        self.blocks: list[Block] = []
        self.figures: list[F.RenderedFigure] = []
        self.warnings: list[str] = []
        #: (what was timed, seconds, unit shown) for the one timings table
        self.timings: list[tuple[str, float | None, str]] = []

    def add(self, *blocks: Block) -> None:
        self.blocks.extend(blocks)

    def timing(self, what: str, seconds: float | None, unit: str = "µs") -> None:
        """A measured, machine-dependent time: listed in the report's one timings table (never in a
        section's own tables, so a rebuild changes only that table).  Per-call and per-step times
        use µs throughout."""
        self.timings.append((what, seconds, unit))

    def figure(self, draw: Callable[[], Any], stem: str, title: str, caption: str) -> None:
        """Draw a figure; a study whose series lack a key the contract promises gets a visible note
        instead of a crash (the rest of the report is still useful)."""
        try:
            fig = draw()
        except KeyError as exc:
            msg = f"figure {stem} not drawn: the study's results lack {exc}"
            self.warnings.append(msg)
            self.add(Note(msg, "warn"))
            return
        rf = F.render(fig, stem, title, caption)
        self.warnings += [f"figure {stem}: {p}" for p in rf.problems]
        self.figures.append(rf)
        self.add(Fig(rf, len(self.figures)))


def data_link(name: str) -> Para:
    """The line that names a study's data file (``data/<name>.json``)."""
    return Para(f"Numbers: `data/{name}.json`.")


def not_built(doc: Doc, name: str) -> None:
    doc.add(Note(f"Not built: the study `{name}` is not available "
                 f"(no module in `studies/` defines NAME = \"{name}\")."))


@dataclass(frozen=True)
class Context:
    """What the sections read: every study's result and what the report derived from them."""

    #: the studies in the report's order, those not built included (their result is ``None``)
    runs: Mapping[str, StudyRun]
    #: the compared paper studies again under the paper-code conventions (:mod:`.comparison`)
    paper_code: Mapping[str, StudyRun]
    #: the code generation's run, and why it is missing or what it fell back to
    codegen: StudyRun | None
    codegen_note: str | None
    #: study name -> module, for the studies ``studies/`` defines
    available: Mapping[str, ModuleType]
    claims: Sequence[Mapping[str, Any]]
    summary: Summary
    #: the scoreboard's winner, and the candidate its rule picks without the winner
    winner: str | None
    runner_up: str | None
    #: package versions and the machine (:func:`.runs.environment`)
    env: Mapping[str, Any]
    quick: bool

    def result(self, name: str) -> CachedResult | None:
        run = self.runs.get(name)
        return None if run is None else run.result

    def all_runs(self) -> dict[str, StudyRun]:
        """Every run the report made: the studies, their paper-code runs and the code generation."""
        return {**self.runs, **self.paper_code, **({self.codegen.name: self.codegen} if self.codegen else {})}


@dataclass(frozen=True)
class Section:
    """One part of the page: a heading and what fills it.

    ``study``: the study the section shows.  The section is on the page when that study is part
    of the report (in ``ctx.runs``), and says "not built" instead of ``render`` when the study has
    no result; without a study it is always on the page.  ``parts``: its subsections, one level
    down; a section with parts is on the page when one of them is.  ``shows``: further studies
    whose results the section presents (so no other section lists them).  ``label``: how the
    report names the study elsewhere (the timings table), when not by ``title``.
    """

    title: str
    anchor: str
    render: Callable[[Doc, Context], None] | None = None
    study: str | None = None
    level: int = 2
    parts: tuple["Section", ...] = ()
    shows: tuple[str, ...] = ()
    label: str | None = None

    def parts_in(self, ctx: Context) -> tuple["Section", ...]:
        """The subsections for ``ctx`` (a section whose parts depend on the studies overrides this)."""
        return self.parts

    def on_page(self, ctx: Context) -> bool:
        parts = self.parts_in(ctx)
        if parts:
            return any(p.on_page(ctx) for p in parts)
        return self.study is None or self.study in ctx.runs

    def put(self, doc: Doc, ctx: Context) -> None:
        """The heading, then the blocks of ``render`` (or the "not built" note), then the parts."""
        if not self.on_page(ctx):
            return
        doc.add(Heading(self.level, self.title, self.anchor))
        if self.study is not None and ctx.result(self.study) is None:
            not_built(doc, self.study)
            return
        if self.render is not None:
            self.render(doc, ctx)
        for p in self.parts_in(ctx):
            p.put(doc, ctx)


def study_section(study: str, title: str, fn: Callable[[Doc, CachedResult], None], *, anchor: str | None = None,
                  level: int = 2, label: str | None = None) -> Section:
    """The section of one study whose ``fn(doc, result)`` draws it from that study's result alone."""
    return Section(title, anchor or study, lambda doc, ctx: fn(doc, ctx.result(study)), study=study, level=level,
                   label=label)


def walk(sections: Sequence[Section]) -> list[Section]:
    """The sections and their static parts, depth first, in page order."""
    out: list[Section] = []
    for s in sections:
        out += [s] + walk(s.parts)
    return out

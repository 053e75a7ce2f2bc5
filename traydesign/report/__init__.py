"""The report: every study turned into claims, figures and tables (``traydesign report``).

Entry point :func:`build_report`; see :mod:`traydesign.report.build` for the layout of the output
folder, :mod:`.cache` for the cache key, :mod:`.summary` for the first screen (what to deploy, the paper
verdict), :mod:`.claims` for how the paper's claims are shown and explained, :mod:`.figures` for the
plots and the palette, :mod:`.figcheck` for the checks every figure passes when saved, :mod:`.render`
for HTML and Markdown.
"""

from .build import PAPER_STUDIES, SCOREBOARD, BuildResult, build_report

__all__ = ["build_report", "BuildResult", "PAPER_STUDIES", "SCOREBOARD"]

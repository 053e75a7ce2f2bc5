"""The report: every study turned into claims, figures and tables (``traydesign report``).

Entry point :func:`build_report`; see :mod:`traydesign.report.build` for the layout of the output
folder, :mod:`.cache` for the cache key, :mod:`.claims` for the paper's claims, :mod:`.figures` for
the plots and the palette, :mod:`.render` for HTML and Markdown.
"""

from .build import PAPER_STUDIES, SCOREBOARD, BuildResult, build_report

__all__ = ["build_report", "BuildResult", "PAPER_STUDIES", "SCOREBOARD"]

"""The report: every study turned into claims, figures and tables (``traydesign report``).

Entry point :func:`build_report` (:mod:`.build`).  The kernel the sections build on:
:mod:`.document` (the page's blocks, figures and sections), :mod:`.runs` (each study's result, from
:mod:`.cache` or computed) and :mod:`.output` (the folder written and swapped in).
:mod:`.contents` lists the sections in page order; they live in :mod:`.sections_paper`,
:mod:`.sections_mujoco`, :mod:`.comparison`, :mod:`.sections_controllers` and :mod:`.robustness`.
:mod:`.summary` makes the first screen (what to deploy, the paper verdict), :mod:`.claims` shows
and explains the paper's claims, :mod:`.figures` draws the plots in one palette, :mod:`.figcheck`
checks every figure when saved, :mod:`.render` writes HTML and Markdown, :mod:`.codegen_run` is
the one door to the code generator.
"""

from .build import BuildResult, build_report
from .claims import PAPER_STUDIES
from .contents import SCOREBOARD

__all__ = ["build_report", "BuildResult", "PAPER_STUDIES", "SCOREBOARD"]

"""The friction-constrained minimum-time planner's pieces: the tray models and their evaluation
(:mod:`.model`), a block-structured NLP for IPOPT (:mod:`.blocks`), the transport NLP in
generator form (:mod:`.problem`), the solve strategy (:mod:`.solve`) and the compiled stage
functions' cache (:mod:`.native`).  :mod:`traydesign.fastest` puts them together (requests,
plans, plan files, the acceptance replay)."""

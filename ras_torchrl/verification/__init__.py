"""How good a trained run is: the paper's claims under adversaries, and the exact references.

- :mod:`.set_quality`: a stage's score while it trains (picks the best checkpoint);
- :mod:`.claims`: Claims 2 and 3 of the paper under every adversary (``stage=eval``);
- :mod:`.arena`: the adversaries, each meeting ``pi_RAS`` and the RA policy under one rule;
  :mod:`.attack` plays a disturbance and holds the one-step adversaries, :mod:`.best_response`
  trains one against a frozen control, :mod:`.falsifier` searches open-loop sequences;
- :mod:`.grid_reference`: the grid's exact sets (2-D and 3-D problems) against the learned ones;
- :mod:`.vtol_kernel`: exact bounds on the VTOL's stage-H kernel (numpy, no learning).
"""

"""``synth fit``: fit the simulator's device parameters to a real rig from a few captures,
proven by a synthetic round trip (issue 23).

* :mod:`synth.fit.protocol`: what to capture (the projector images, the frames, the template);
* :mod:`synth.fit.captures`: ``captures.yaml`` and the raw frames, checked as they are read;
* :mod:`synth.fit.simulate`: the protocol rendered through the whole pipeline for a drawn rig;
* :mod:`synth.fit.parameters`: one registry entry per fitted config key (its block, its truth
  draw, its round-trip error and target);
* the blocks, one module each: :mod:`~synth.fit.sensor` (EMVA 1288), :mod:`~synth.fit.response`
  (projector response and contrast), :mod:`~synth.fit.crosstalk`, :mod:`~synth.fit.vignetting`,
  :mod:`~synth.fit.lens` (camera blur, focus, f-number), :mod:`~synth.fit.projector_focus`;
* :mod:`synth.fit.engine`: running the blocks, the fitted overlay, the closure;
* :mod:`synth.fit.report`: ``fitted.yaml``, ``fit.json``, ``report.md`` and its plots.
"""

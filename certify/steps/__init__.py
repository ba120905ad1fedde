"""Step certificates: the Fig. 2 steps from rest proven to converge, for every constant parameter in a box.

A step is certified on a box when a rigorous reachable tube of the loop (:mod:`certify.tube`; the reduced model
Eq. 11, or the full model Eq. 52 with ``StepOptions(model="full")``, :mod:`certify.steps.full`) from rest stays in
the model's domain and ends inside a terminal set of an exactly verified common P around the target
(:mod:`certify.steps.terminal`). :func:`run_steps` writes a ``steps`` certificate
(:mod:`certify.steps.file`); ``certify.load(F).tube(theta, x_pd)`` returns the tube. docs/steps.md.
"""
from certify.steps.run import run_steps
from certify.steps.solve import StepOptions, certify_box

__all__ = ["run_steps", "certify_box", "StepOptions"]

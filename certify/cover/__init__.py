"""Coverage of a parameter box by exactly verified PDLF certificates (kind ``"pdlf-cover"``).

The uncertainty box (default Table 3) is the root of a binary box tree. Each box is one
independent job (:func:`solve_box`): a refutation check (a frozen T-S vertex matrix that is
not Hurwitz, confirmed exactly, proves that no T-S certificate exists on the box), a PDLF
search (:func:`certify.pdlf.solve_pdlf`) whose result is *certified* only if it passes
:func:`certify.pdlf.verify_pdlf`, otherwise a midpoint split of one dimension (``rule``) until
every splittable dimension is at most ``min_width`` of its root width (then *undecided*).
Each sub-box has its own ``P(theta)``: theta never changes in time, so no continuity between
boxes is needed.

Region-of-attraction mode (``CoverConfig(roa_step=S)``, ``certify cover --roa-step S``):
every box LMI also carries the ROA constraints of :class:`certify.pdlf.RoaTarget` for the step
``S``, and a box is *certified* only if, besides the exact PDLF verification, the exact
sufficient test :func:`certify.bounds.pdlf_box_bound` ``.ok(S)`` holds - the test
:func:`certify.roa.analyze` applies to the finished file (docs/roa.md Sec. 8).

Loading (:func:`certify.load`, kind :data:`COVER` in :data:`certify.kinds.KINDS`) re-verifies every
box claimed certified and every refutation witness exactly; the loaded
:class:`CoverCertificate` offers ``P(theta)``, ``sector_bounds(theta)``, their vectorized
forms ``P_batch`` / ``sector_batch``, ``vertices(theta)``, ``box_of(theta)``.

Modules (one idea each)
-----------------------
config       :class:`CoverConfig` (what determines the tree), :func:`config_from_toml`
box          one box as a Dask task: :func:`refute`, :func:`solve_box`
split        :func:`choose_split` (rules ``lyapunov``, ``widest``, ``roa``)
target       the ROA target of a box: :func:`roa_target` and its exact test
certificate  :class:`CoverCertificate`, :class:`CoverBox`, the dataset layout (:data:`STATUS_CODES`)
verify       the exact re-verification run by :func:`certify.load`
store        the HDF5 file: :func:`write_cover` (atomic), :func:`load_cover`, resume records
run          the driver :func:`run_cover`
plot         :func:`plot_coverage`
"""
from certify.cover.box import refute, solve_box
from certify.cover.certificate import KIND, STATUS_CODES, CoverBox, CoverCertificate
from certify.cover.config import RULES, ROA_P_COORDS, CoverConfig, config_from_toml
from certify.cover.plot import plot_coverage
from certify.cover.run import CoverRun, incomplete_note, run_cover
from certify.cover.split import choose_split
from certify.cover.store import ConfigMismatch, load_cover, write_cover
from certify.cover.target import roa_target
from certify.cover.verify import COVER

__all__ = ["CoverConfig", "CoverCertificate", "CoverBox", "CoverRun", "run_cover", "solve_box", "refute",
           "choose_split", "roa_target", "load_cover", "write_cover", "ConfigMismatch", "plot_coverage",
           "incomplete_note", "KIND", "RULES", "STATUS_CODES",
           "config_from_toml", "ROA_P_COORDS", "COVER"]

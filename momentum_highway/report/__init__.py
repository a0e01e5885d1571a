"""The reproduction report: the paper's claims tested on our results (``claims``), written
out as ``report.md`` with tables and figures (``render``)."""

from momentum_highway.report.claims import (
    AGREES,
    DISAGREES,
    NOT_TESTED,
    PARTLY,
    Claim,
    evaluate_claims,
    predicted_admission_shares,
)
from momentum_highway.report.render import build_report

__all__ = [
    "AGREES",
    "DISAGREES",
    "NOT_TESTED",
    "PARTLY",
    "Claim",
    "build_report",
    "evaluate_claims",
    "predicted_admission_shares",
]

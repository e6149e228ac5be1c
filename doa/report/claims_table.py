"""The claims table: every claim of the paper judged from the evidence, in the paper's order.

The judges live by section (:mod:`doa.report.claims_domain`: abstract, §1, §3.3, §5 and Example 3;
:mod:`doa.report.claims_examples`: Examples 1 and 2); their shared vocabulary is :mod:`doa.report.claims`.
"""

from __future__ import annotations

from doa.report.claims import Claim, Evidence, summary
from doa.report.claims_domain import domain_claims, general_claims
from doa.report.claims_examples import example1_claims, example2_claims

__all__ = ["claims", "summary"]


def claims(ev: Evidence) -> list[Claim]:
    """Judge every claim of the paper from ``ev`` (abstract, §1, §3.3, §4.1-4.3, §5, in the paper's order)."""
    return [*general_claims(ev), *example1_claims(ev), *example2_claims(ev), *domain_claims(ev)]

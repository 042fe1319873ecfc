"""The studies: paper, compare, campaign, tune, the observer-gain study (docs/tuning.md, docs/paper_claims.md)."""

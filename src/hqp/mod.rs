//! Strict hierarchical QP (eq. 1). Being written: see the HQP issue.

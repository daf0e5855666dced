//! The working sets a dense solve ends with, kept by the caller to warm-start the next solve of a
//! similar problem ([`super::DenseHqp::solve_from`]).

use super::problem::HqpStructure;
use crate::{check, Error};
use serde::{Deserialize, Serialize};

/// Which constraint rows each level's reduced QP held at a bound when its solve ended: per
/// level, one entry per row of the level's QP — the n bounds on χ, then the general rows `C` —
/// −1 at its lower bound, +1 at its upper bound, 0 free.
///
/// In a control loop the active set rarely changes between 1 ms periods, so the previous
/// period's working set usually is the next optimum's: level 1 then takes one active-set
/// iteration instead of one per active row. It is a hint only — a row that no longer fits is
/// dropped from it and the cold start is the fallback — so the optimum is the same to
/// round-off; a controller keeps it in its state so that a restored snapshot replays bit for
/// bit.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkingSets {
    /// Per level, per row (bounds, then general rows): −1, 0 or +1. Empty: no hint yet.
    pub levels: Vec<Vec<i8>>,
}

impl WorkingSets {
    /// All rows free (a cold start) for problems of `structure`.
    pub fn new(structure: &HqpStructure) -> Self {
        let rows = structure.n + structure.general_rows;
        Self {
            levels: vec![vec![0; rows]; structure.level_rows.len()],
        }
    }

    /// Whether no level holds any row.
    pub fn is_cold(&self) -> bool {
        self.levels.iter().flatten().all(|&s| s == 0)
    }

    /// Every row free again.
    pub fn clear(&mut self) {
        self.levels.iter_mut().for_each(|l| l.fill(0));
    }

    /// `Err` unless these are working sets for `structure`: one entry list per level, each with
    /// one entry per bound and general row, every entry −1, 0 or +1. Allocation-free.
    pub fn validate(&self, structure: &HqpStructure) -> Result<(), Error> {
        check::size(
            "working sets (levels)",
            self.levels.len(),
            structure.level_rows.len(),
        )?;
        let rows = structure.n + structure.general_rows;
        for (k, level) in self.levels.iter().enumerate() {
            check::size(
                "working set rows (bounds + general rows)",
                level.len(),
                rows,
            )?;
            if let Some(i) = level.iter().position(|s| !(-1..=1).contains(s)) {
                return Err(Error::InvalidProblem(format!(
                    "working set of level {}: row {} has side {}, not -1, 0 or 1",
                    k + 1,
                    i + 1,
                    level[i]
                )));
            }
        }
        Ok(())
    }
}

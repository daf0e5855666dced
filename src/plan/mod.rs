//! Trajectories for the tool: quintic polynomials (the paper's "quintic polynomial approach",
//! Sec. III-A) and the impact sequence — pre-impact pose → approach along the surface normal at
//! the speed the impact model asks for → contact → retreat — repeated as in the paper's
//! experiments (three impacts per force level, 3 s apart).

mod quintic;
mod sequence;

pub use quintic::{Quintic, Segment};
pub use sequence::{
    approach_ramp, ContactDetection, ImpactCounts, ImpactRequest, Phase, Planner, PlannerSettings,
    Reference, ToolState,
};

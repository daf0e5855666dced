//! The run file's scheduled inputs (README, "Run file": `impacts`, `preconfigure`) as FMU input
//! actions due at the first state with `t_ns ≥ t`.

use crate::runfile::Robot;

/// What to set on the FMU.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Set `preconfigure` to this value.
    Preconfigure(bool),
    /// Set `impact.position[1..3]`, `impact.normal[1..3]`, `impact.force`,
    /// `impact.repetitions`, then increment `impact.request`.
    Impact {
        /// m, world frame.
        position: [f64; 3],
        /// Outward surface normal.
        normal: [f64; 3],
        /// Desired peak force, N.
        force: f64,
        /// Impacts of this request.
        repetitions: i32,
    },
}

/// One action and its due time.
#[derive(Debug, Clone, PartialEq)]
pub struct Scheduled {
    /// Due at the first state with `t_ns ≥` this, ns.
    pub t_ns: i64,
    /// The action.
    pub action: Action,
}

/// The actions of one robot in time order, consumed as the run advances.
#[derive(Debug, Clone, Default)]
pub struct Schedule {
    items: Vec<Scheduled>,
    next: usize,
}

/// Seconds to integer ns (rounded).
pub fn seconds_to_ns(t: f64) -> i64 {
    (t * 1e9).round() as i64
}

impl Schedule {
    /// The schedule of `robot` (validated run file). At equal times a `preconfigure` change
    /// comes before an impact; otherwise the run file's order is kept.
    pub fn new(robot: &Robot) -> Self {
        let mut items: Vec<(u8, Scheduled)> = robot
            .preconfigure
            .iter()
            .map(|p| {
                (
                    0,
                    Scheduled {
                        t_ns: seconds_to_ns(p.t),
                        action: Action::Preconfigure(p.on),
                    },
                )
            })
            .chain(robot.impacts.iter().map(|i| {
                (
                    1,
                    Scheduled {
                        t_ns: seconds_to_ns(i.t),
                        action: Action::Impact {
                            position: i.position,
                            normal: i.normal,
                            force: i.force,
                            // Validated to be in 1..=i32::MAX.
                            repetitions: i32::try_from(i.repetitions).unwrap_or(i32::MAX),
                        },
                    },
                )
            }))
            .collect();
        items.sort_by_key(|(order, s)| (s.t_ns, *order));
        Self {
            items: items.into_iter().map(|(_, s)| s).collect(),
            next: 0,
        }
    }

    /// Whether any impact is scheduled (the FMU must then have the impact inputs).
    pub fn has_impacts(&self) -> bool {
        self.items
            .iter()
            .any(|s| matches!(s.action, Action::Impact { .. }))
    }

    /// Whether any preconfigure change is scheduled.
    pub fn has_preconfigure(&self) -> bool {
        self.items
            .iter()
            .any(|s| matches!(s.action, Action::Preconfigure(_)))
    }

    /// The actions that became due at `t_ns` (each returned once, in order).
    pub fn due(&mut self, t_ns: i64) -> &[Scheduled] {
        let start = self.next;
        while self.next < self.items.len() && self.items[self.next].t_ns <= t_ns {
            self.next += 1;
        }
        &self.items[start..self.next]
    }

    /// Actions not yet due.
    pub fn pending(&self) -> usize {
        self.items.len() - self.next
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runfile::{Impact, Preconfigure};

    fn robot() -> Robot {
        Robot {
            id: "r".into(),
            parameters: Default::default(),
            scene: serde_json::json!({}),
            impacts: vec![
                Impact {
                    t: 2.0,
                    position: [0.5, 0.0, 0.1],
                    normal: [0.0, 0.0, 1.0],
                    force: 20.0,
                    repetitions: 2,
                },
                Impact {
                    t: 1.0,
                    position: [0.4, 0.0, 0.1],
                    normal: [0.0, 0.0, 1.0],
                    force: 25.0,
                    repetitions: 1,
                },
            ],
            preconfigure: vec![Preconfigure { t: 1.0, on: true }],
        }
    }

    #[test]
    fn actions_come_due_once_at_the_first_state_not_before_them() {
        let mut s = Schedule::new(&robot());
        assert!(s.has_impacts() && s.has_preconfigure());
        assert!(s.due(0).is_empty());
        assert!(s.due(999_999_999).is_empty());
        let due = s.due(1_000_000_000).to_vec();
        assert_eq!(due.len(), 2);
        assert_eq!(due[0].action, Action::Preconfigure(true));
        assert!(matches!(due[1].action, Action::Impact { force, .. } if force == 25.0));
        assert!(s.due(1_000_000_000).is_empty(), "each action once");
        assert_eq!(s.pending(), 1);
        // A gap: the state after 2 s gets the action due at 2 s.
        let due = s.due(2_500_000_000).to_vec();
        assert_eq!(due.len(), 1);
        assert!(matches!(
            due[0].action,
            Action::Impact { repetitions: 2, .. }
        ));
        assert_eq!(s.pending(), 0);
        assert!(s.due(i64::MAX).is_empty());
    }

    #[test]
    fn seconds_round_to_ns() {
        assert_eq!(seconds_to_ns(0.001), 1_000_000);
        assert_eq!(seconds_to_ns(1.0000000004), 1_000_000_000);
        assert_eq!(seconds_to_ns(40.0), 40_000_000_000);
    }

    #[test]
    fn an_empty_robot_has_no_actions() {
        let mut r = robot();
        r.impacts.clear();
        r.preconfigure.clear();
        let mut s = Schedule::new(&r);
        assert!(!s.has_impacts() && !s.has_preconfigure());
        assert!(s.due(i64::MAX).is_empty());
    }
}

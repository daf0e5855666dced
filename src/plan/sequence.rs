use super::Segment;
use crate::spatial::Se3;
use nalgebra::{Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// Timing and geometry of an impact sequence.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerSettings {
    /// Height of the pre-impact pose above the impact point, along the surface normal \[m\]. Default 0.03.
    pub pre_impact_height: f64,
    /// Duration of the move from wherever the tool is to the pre-impact pose \[s\]. Default 3.
    pub move_duration: f64,
    /// Shortest approach from the pre-impact pose to the surface \[s\]. The approach lasts
    /// `max(this, 2 h / v)`; its quintic always lasts `2 h / v` (see [`approach_ramp`]), so a
    /// faster approach first waits at the pre-impact pose for the difference. Default 0.5.
    pub min_approach_duration: f64,
    /// Duration of the retreat from the surface to the pre-impact pose \[s\]. Default 1.
    pub retreat_duration: f64,
    /// Time between the starts of two impacts of one request \[s\] (the paper: 3 s); when an
    /// approach and its retreat take longer, the next impact starts when the retreat ends. Default 3.
    pub impact_period: f64,
    /// Lowest and highest approach speed the planner accepts from the impact model [m/s].
    /// Defaults 0.002 and 0.25.
    pub min_approach_speed: f64,
    /// See `min_approach_speed`.
    pub max_approach_speed: f64,
    /// How far past the nominal surface the reference may continue before the impact counts as
    /// missed and the tool retreats \[m\]. Default 0.02 (a surface up to ~1.5 cm below the nominal
    /// one is still found: the tool lags the reference).
    pub overshoot: f64,
    /// The band test: contact when the tool is within this distance of the nominal surface (or
    /// past it) and its normal velocity has dropped below half the approach speed \[m\]. Default 0.005.
    pub contact_band: f64,
    /// The force test: contact when the estimated contact force along the surface's outward
    /// normal (the external-torque observer's, [`ToolState::force`]) exceeds this \[N\]. Default 1
    /// (the force of a gentle touch rises at ~1 N/ms: a higher threshold is a later detection; free
    /// motion in the built-in simulator stays below 0.01 N).
    pub contact_force_threshold: f64,
    /// Which of the two tests ends an approach. Default `force`.
    pub contact_detection: ContactDetection,
}

/// Which test ends an approach as "contact" (see [`PlannerSettings`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactDetection {
    /// The estimated force along the normal exceeds `contact_force_threshold`: finds the surface
    /// wherever it is, and a stalled approach is no contact.
    Force,
    /// The geometric band test alone (for importers that cannot give a fresh q̇ every period,
    /// which the observer needs): a surface more than `contact_band` above the nominal one is
    /// never found, and an approach that stalls within the band counts as a contact.
    Band,
    /// Either test.
    Either,
}

impl Default for PlannerSettings {
    fn default() -> Self {
        Self {
            pre_impact_height: 0.03,
            move_duration: 3.0,
            min_approach_duration: 0.5,
            retreat_duration: 1.0,
            impact_period: 3.0,
            min_approach_speed: 0.002,
            max_approach_speed: 0.25,
            overshoot: 0.02,
            contact_band: 0.005,
            contact_force_threshold: 1.0,
            contact_detection: ContactDetection::Force,
        }
    }
}

impl PlannerSettings {
    /// Checks every field's domain.
    pub fn validate(&self) -> Result<(), crate::Error> {
        let positive = [
            ("planner.pre_impact_height", self.pre_impact_height),
            ("planner.move_duration", self.move_duration),
            ("planner.min_approach_duration", self.min_approach_duration),
            ("planner.retreat_duration", self.retreat_duration),
            ("planner.impact_period", self.impact_period),
            ("planner.min_approach_speed", self.min_approach_speed),
            ("planner.max_approach_speed", self.max_approach_speed),
            ("planner.overshoot", self.overshoot),
            ("planner.contact_band", self.contact_band),
            (
                "planner.contact_force_threshold",
                self.contact_force_threshold,
            ),
        ];
        for (what, v) in positive {
            crate::check::positive(what, v)?;
        }
        if self.min_approach_speed > self.max_approach_speed {
            return Err(crate::Error::InvalidProblem(
                "planner.min_approach_speed exceeds planner.max_approach_speed".into(),
            ));
        }
        Ok(())
    }
}

/// Duration of the approach quintic from rest at height `h` above the surface to speed `v` at
/// the surface, zero accelerations at both ends: `T = 2h/v` \[s\].
///
/// In normalised time τ = t/T and path s = depth/h this quintic has `s'(1) = r = vT/h` and
/// `s''(τ) = τ(1 − τ)(60 − 24r + (60r − 120)τ)`; `s'(τ) = τ²((30 − 15r)τ² + (28r − 60)τ + 30 − 12r)`.
/// The depth is monotone for `r ≤ 5/2` only (beyond it `s'` starts negative: the tool first
/// moves away from the surface, as `T = max(0.5 s, 2h/v)` did above 0.12 m/s with h = 3 cm), and
/// the speed rises monotonically to v, never above it, for `5/3 ≤ r ≤ 5/2`. `r = 2` is inside
/// both ranges for every speed, so the approach's timing cannot break either.
pub fn approach_ramp(h: f64, v: f64) -> f64 {
    2.0 * h / v
}

/// One requested impact (or series of impacts at one force).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImpactRequest {
    /// Impact point on the surface, world frame \[m\].
    pub position: Vector3<f64>,
    /// Outward surface normal (unit), world frame.
    pub normal: Vector3<f64>,
    /// Desired peak impact force \[N\].
    pub force: f64,
    /// How many impacts, `impact_period` apart.
    pub repetitions: u32,
}

/// Where the sequence is. `as u8` gives the code the FMU reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u8)]
pub enum Phase {
    /// Holding a pose, no request pending.
    Hold = 0,
    /// Moving to the pre-impact pose.
    ToPreImpact = 1,
    /// Waiting at the pre-impact pose for the next impact's start time.
    Dwell = 2,
    /// Moving along −n̂ towards the surface, reaching the planned speed at the surface.
    Approach = 3,
    /// Past the planned contact instant, still moving at the approach speed until contact.
    Press = 4,
    /// Moving back to the pre-impact pose after contact (or a missed impact).
    Retreat = 5,
}

/// How the impacts of a planner ended so far. Serialised as the pair `[contacts, missed]`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(into = "(u32, u32)")]
pub struct ImpactCounts {
    /// Impacts with detected contact.
    pub contacts: u32,
    /// Impacts that overshot the surface without contact.
    pub missed: u32,
}

impl From<ImpactCounts> for (u32, u32) {
    fn from(c: ImpactCounts) -> Self {
        (c.contacts, c.missed)
    }
}

/// The measured tool state the planner watches for contact.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ToolState {
    /// Tool position, world frame \[m\].
    pub position: Vector3<f64>,
    /// Tool linear velocity, world frame [m/s].
    pub velocity: Vector3<f64>,
    /// Estimated external force on the tool, world frame \[N\] (the controller's momentum
    /// observer); zero where none is known.
    pub force: Vector3<f64>,
}

/// What the tool should do now.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reference {
    /// Desired pose.
    pub pose: Se3,
    /// Desired world twist (linear, angular).
    pub twist: Vector6<f64>,
    /// Current phase.
    pub phase: Phase,
    /// Approach speed of the current or last impact [m/s] (0 before the first).
    pub approach_speed: f64,
}

/// The impact-sequence state machine. Holds no heap data: it is `Copy`, so a controller snapshot
/// is a plain copy.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Planner {
    settings: PlannerSettings,
    phase: Phase,
    segment: Segment,
    request: Option<ImpactRequest>,
    pending: Option<ImpactRequest>,
    done: u32,
    next_start: f64,
    approach_speed: f64,
    press_start: Option<(f64, Vector3<f64>)>,
    contacts: u32,
    missed: u32,
}

impl Planner {
    /// A planner holding `pose` from `t` on.
    pub fn new(settings: PlannerSettings, pose: Se3, t: f64) -> Self {
        Self {
            settings,
            phase: Phase::Hold,
            segment: Segment::hold(pose, t),
            request: None,
            pending: None,
            done: 0,
            next_start: t,
            approach_speed: 0.0,
            press_start: None,
            contacts: 0,
            missed: 0,
        }
    }

    /// Checks a restored planner (a snapshot may come from untrusted bytes): valid settings,
    /// segment and requests, finite times and speeds. The update then cannot panic and its
    /// references stay finite.
    pub fn validate(&self) -> Result<(), crate::Error> {
        self.settings.validate()?;
        self.segment.validate()?;
        let bad = |what: &str| Err(crate::Error::InvalidProblem(format!("planner: {what}")));
        for r in self.request.iter().chain(self.pending.iter()) {
            let finite = r
                .position
                .iter()
                .chain(r.normal.iter())
                .all(|x| x.is_finite());
            if !finite
                || (r.normal.norm() - 1.0).abs() > 1e-6
                || !(r.force.is_finite() && r.force >= 0.0)
            {
                return bad(
                    "a request has a non-finite position, a normal that is not unit or a bad force",
                );
            }
        }
        let speed_ok = self.approach_speed.is_finite() && self.approach_speed >= 0.0;
        if !(self.next_start.is_finite() && speed_ok) {
            return bad("the next start time or the approach speed is not finite");
        }
        if let Some((t, p)) = self.press_start {
            if !t.is_finite() || !p.iter().all(|x| x.is_finite()) {
                return bad("the press start is not finite");
            }
        }
        Ok(())
    }

    /// The normal of the impact under way, else of the one pending, if any.
    pub fn normal(&self) -> Option<Vector3<f64>> {
        self.request.or(self.pending).map(|r| r.normal)
    }

    /// Impacts with detected contact, and impacts that overshot without contact, so far.
    pub fn counts(&self) -> ImpactCounts {
        ImpactCounts {
            contacts: self.contacts,
            missed: self.missed,
        }
    }

    /// Queues a request; it starts now if the planner holds, else when the current one ends (a
    /// newer pending request replaces an older one).
    pub fn request(&mut self, request: ImpactRequest) {
        self.pending = Some(request);
    }

    fn pre_impact(&self, r: &ImpactRequest) -> Se3 {
        let hold = self.segment.end();
        Se3::new(
            hold.rotation,
            r.position + r.normal * self.settings.pre_impact_height,
        )
    }

    fn start_request(&mut self, t: f64, r: ImpactRequest, from: Se3) {
        self.request = Some(r);
        self.done = 0;
        let target = Se3::new(
            from.rotation,
            r.position + r.normal * self.settings.pre_impact_height,
        );
        self.segment = Segment::new(from, target, t, self.settings.move_duration, 0.0);
        self.phase = Phase::ToPreImpact;
        self.next_start = t + self.settings.move_duration;
    }

    /// Advances to time `t` and returns the reference. `approach_speed(request)` is asked once per
    /// impact, at the start of its approach, for the speed the impact model (eq. 10) gives for
    /// the request's force along its normal; it is clamped to the settings' range. Allocation-free.
    pub fn update(
        &mut self,
        t: f64,
        tool: &ToolState,
        approach_speed: &mut dyn FnMut(&ImpactRequest) -> f64,
    ) -> Reference {
        let s = self.settings;
        // A pending request starts once nothing else runs.
        if matches!(self.phase, Phase::Hold) {
            if let Some(r) = self.pending.take() {
                let (pose, _) = self.segment.eval(t);
                self.start_request(t, r, pose);
            }
        }
        while let Some(r) = self.request {
            match self.phase {
                Phase::ToPreImpact | Phase::Retreat if t >= self.segment.t_end() => {
                    if self.done >= r.repetitions {
                        self.finish(t);
                    } else {
                        self.phase = Phase::Dwell;
                        let end = self.segment.end();
                        self.segment = Segment::hold(end, self.segment.t_end());
                    }
                }
                Phase::Dwell if t >= self.next_start => {
                    let v = approach_speed(&r);
                    let v = if v.is_finite() {
                        v
                    } else {
                        s.min_approach_speed
                    };
                    let v = v.clamp(s.min_approach_speed, s.max_approach_speed);
                    self.approach_speed = v;
                    let ramp = approach_ramp(s.pre_impact_height, v);
                    let duration = s.min_approach_duration.max(ramp);
                    let from = self.pre_impact(&r);
                    let to = Se3::new(from.rotation, r.position);
                    // Before its quintic starts a segment holds its start pose at rest.
                    self.segment = Segment::new(from, to, t + duration - ramp, ramp, v);
                    self.phase = Phase::Approach;
                    self.next_start = t + s.impact_period.max(duration + s.retreat_duration);
                    self.press_start = None;
                }
                Phase::Approach if t >= self.segment.t_end() => {
                    self.phase = Phase::Press;
                    self.press_start = Some((self.segment.t_end(), self.segment.end().translation));
                }
                _ => break,
            }
        }
        // Contact watch while going down.
        if let (Some(r), Phase::Approach | Phase::Press) = (self.request, self.phase) {
            let height = r.normal.dot(&(tool.position - r.position));
            let vn = r.normal.dot(&tool.velocity);
            let (reference, _) = self.reference_pose(t, &r);
            let ref_depth = -r.normal.dot(&(reference.translation - r.position));
            // In contact the surface stops the tool; without a surface it keeps following the
            // reference past it, which is a miss once the reference is `overshoot` deep.
            let band = height <= s.contact_band && vn > -0.5 * self.approach_speed;
            let force = r.normal.dot(&tool.force) > s.contact_force_threshold;
            let contact = match s.contact_detection {
                ContactDetection::Force => force,
                ContactDetection::Band => band,
                ContactDetection::Either => force || band,
            };
            let missed = ref_depth >= s.overshoot;
            if contact || missed {
                if contact {
                    self.contacts = self.contacts.saturating_add(1);
                } else {
                    self.missed = self.missed.saturating_add(1);
                }
                self.done = self.done.saturating_add(1);
                let back = self.pre_impact(&r);
                self.segment = Segment::new(reference, back, t, s.retreat_duration, 0.0);
                self.phase = Phase::Retreat;
                self.press_start = None;
            }
        }
        let (pose, twist) = match self.request {
            Some(r) => self.reference_pose(t, &r),
            None => self.segment.eval(t),
        };
        Reference {
            pose,
            twist,
            phase: self.phase,
            approach_speed: self.approach_speed,
        }
    }

    fn reference_pose(&self, t: f64, r: &ImpactRequest) -> (Se3, Vector6<f64>) {
        match (self.phase, self.press_start) {
            (Phase::Press, Some((t0, p0))) => {
                // Keep moving into the surface at the approach speed.
                let v = -r.normal * self.approach_speed;
                let pose = Se3::new(self.segment.end().rotation, p0 + v * (t - t0));
                (pose, Vector6::new(v.x, v.y, v.z, 0.0, 0.0, 0.0))
            }
            _ => self.segment.eval(t),
        }
    }

    fn finish(&mut self, t: f64) {
        let end = self.segment.end();
        self.segment = Segment::hold(end, t);
        self.request = None;
        self.phase = Phase::Hold;
        if let Some(r) = self.pending.take() {
            self.start_request(t, r, end);
        }
    }
}

//! The wire contract of PROTOCOL.md: key expressions ("Key expressions"), the canonical layout
//! string and its schema hash ("configure"), the binary `state` / `command` messages ("Per-step
//! messages") and the JSON control messages ("Control messages").
//!
//! Decoding checks, in this order: at least a header (32 bytes), magic, version, kind, schema
//! hash, exact length, finite numbers. A message from a peer configured with another joint count
//! therefore reports the more telling wrong *schema* rather than a wrong length.

use serde::{Deserialize, Serialize};

/// Protocol version: the header's `version` and `configure`'s `protocol` (PROTOCOL.md,
/// "Versioning").
pub const VERSION: u16 = 1;
/// The header's magic bytes.
pub const MAGIC: [u8; 4] = *b"PIMP";
/// Header length, bytes (PROTOCOL.md, "Per-step messages").
pub const HEADER_LEN: usize = 32;
/// `kind` of a `state` message.
pub const KIND_STATE: u16 = 1;
/// `kind` of a `command` message.
pub const KIND_COMMAND: u16 = 2;

/// `state.flags` bit 0: a robot–environment contact exists.
pub const FLAG_CONTACT: u32 = 1 << 0;
/// `state.flags` bit 1: the previous period ran the safe hold.
pub const FLAG_HELD: u32 = 1 << 1;
/// `state.flags` bit 2: the recording has a gap before this sample.
pub const FLAG_GAP: u32 = 1 << 2;

/// The canonical layout string for `n` joints (PROTOCOL.md, "configure"); generated, never typed.
pub fn layout(n: usize) -> String {
    format!(
        "preimpact/{VERSION};state{{k:u64,t_ns:i64,q:f64[{n}],dq:f64[{n}],f:f64[3],flags:u32,pad:u32}};\
         command{{k:u64,t_ns:i64,tau:f64[{n}],status:u32,pad:u32}}"
    )
}

/// FNV-1a, 64 bit (offset basis 0xcbf29ce484222325, prime 0x100000001b3).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The schema hash of `n` joints: FNV-1a 64 of [`layout`].
pub fn schema(n: usize) -> u64 {
    fnv1a64(layout(n).as_bytes())
}

/// A schema hash as `configure` spells it: `0x` + 16 lower-case hex digits.
pub fn schema_hex(hash: u64) -> String {
    format!("0x{hash:016x}")
}

/// Length of a `state` message for `n` joints: 32 + 8·(2n + 3) + 8.
pub const fn state_len(n: usize) -> usize {
    HEADER_LEN + 8 * (2 * n + 3) + 8
}

/// Length of a `command` message for `n` joints: 32 + 8·n + 8.
pub const fn command_len(n: usize) -> usize {
    HEADER_LEN + 8 * n + 8
}

/// Why a binary message was discarded (PROTOCOL.md, "Per-step messages": malformed vs
/// wrong-schema).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// Wrong length, magic or version, or a non-finite number.
    #[error("malformed message: {0}")]
    Malformed(String),
    /// A well-formed header of the other message kind (counted as malformed).
    #[error("wrong message kind {got}, expected {expected}")]
    Kind {
        /// The kind this receiver accepts.
        expected: u16,
        /// The kind in the header.
        got: u16,
    },
    /// The schema hash is not the configured one.
    #[error("wrong schema {}, expected {}", schema_hex(*got), schema_hex(*expected))]
    Schema {
        /// The configured hash.
        expected: u64,
        /// The hash in the header.
        got: u64,
    },
}

/// The header fields common to both messages.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Header {
    /// Step index.
    pub k: u64,
    /// Simulated time of step k, ns.
    pub t_ns: i64,
}

/// A `state` message (simulator → bridge).
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    /// Step index.
    pub k: u64,
    /// Simulated time, ns.
    pub t_ns: i64,
    /// Joint positions, rad (n).
    pub q: Vec<f64>,
    /// Joint velocities, rad/s (n).
    pub dq: Vec<f64>,
    /// Total contact force on the robot, world axes, N.
    pub f: [f64; 3],
    /// `FLAG_*` bits.
    pub flags: u32,
}

impl State {
    /// A zero state of `n` joints (a buffer to decode into).
    pub fn zeros(n: usize) -> Self {
        Self {
            k: 0,
            t_ns: 0,
            q: vec![0.0; n],
            dq: vec![0.0; n],
            f: [0.0; 3],
            flags: 0,
        }
    }
}

/// A `command` message (bridge → simulator).
#[derive(Debug, Clone, PartialEq)]
pub struct Command {
    /// Echo of the state's k.
    pub k: u64,
    /// Echo of the state's t_ns.
    pub t_ns: i64,
    /// Joint torques, N·m (n).
    pub tau: Vec<f64>,
    /// The FMU's status for this step (0 OK, 1 Warning, 2 Discard, 3 Error).
    pub status: u32,
}

fn put_header(out: &mut Vec<u8>, kind: u16, schema: u64, k: u64, t_ns: i64) {
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&kind.to_le_bytes());
    out.extend_from_slice(&schema.to_le_bytes());
    out.extend_from_slice(&k.to_le_bytes());
    out.extend_from_slice(&t_ns.to_le_bytes());
}

fn put_f64s(out: &mut Vec<u8>, v: &[f64]) {
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

/// Encodes a `state` into `out` (cleared first).
pub fn encode_state(s: &State, schema: u64, out: &mut Vec<u8>) {
    out.clear();
    put_header(out, KIND_STATE, schema, s.k, s.t_ns);
    put_f64s(out, &s.q);
    put_f64s(out, &s.dq);
    put_f64s(out, &s.f);
    out.extend_from_slice(&s.flags.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
}

/// Encodes a `command` into `out` (cleared first).
pub fn encode_command(c: &Command, schema: u64, out: &mut Vec<u8>) {
    out.clear();
    put_header(out, KIND_COMMAND, schema, c.k, c.t_ns);
    put_f64s(out, &c.tau);
    out.extend_from_slice(&c.status.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    let mut a = [0; 4];
    a.copy_from_slice(&b[at..at + 4]);
    u32::from_le_bytes(a)
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

/// Reads `out.len()` finite f64 from `b` at `at`; `name` names the field in the error.
fn f64s_at(b: &[u8], at: usize, out: &mut [f64], name: &str) -> Result<(), DecodeError> {
    for (i, x) in out.iter_mut().enumerate() {
        let v = f64::from_bits(u64_at(b, at + 8 * i));
        if !v.is_finite() {
            return Err(DecodeError::Malformed(format!("{name}[{i}] is {v}")));
        }
        *x = v;
    }
    Ok(())
}

/// Checks the header of a message of `kind` whose exact length is `len`.
fn check_header(b: &[u8], kind: u16, schema: u64, len: usize) -> Result<Header, DecodeError> {
    if b.len() < HEADER_LEN {
        return Err(DecodeError::Malformed(format!(
            "{} bytes, shorter than the {HEADER_LEN}-byte header",
            b.len()
        )));
    }
    if b[0..4] != MAGIC {
        return Err(DecodeError::Malformed(format!("bad magic {:?}", &b[0..4])));
    }
    let version = u16_at(b, 4);
    if version != VERSION {
        return Err(DecodeError::Malformed(format!(
            "version {version}, expected {VERSION}"
        )));
    }
    let got = u16_at(b, 6);
    if got != kind {
        return Err(DecodeError::Kind {
            expected: kind,
            got,
        });
    }
    let got = u64_at(b, 8);
    if got != schema {
        return Err(DecodeError::Schema {
            expected: schema,
            got,
        });
    }
    if b.len() != len {
        return Err(DecodeError::Malformed(format!(
            "{} bytes, expected {len}",
            b.len()
        )));
    }
    Ok(Header {
        k: u64_at(b, 16),
        t_ns: u64_at(b, 24) as i64,
    })
}

/// Decodes a `state` of `out.q.len()` joints into `out` (allocation-free). On error `out` may
/// hold a partial message and must not be used.
pub fn decode_state_into(b: &[u8], schema: u64, out: &mut State) -> Result<(), DecodeError> {
    let n = out.q.len();
    let h = check_header(b, KIND_STATE, schema, state_len(n))?;
    out.k = h.k;
    out.t_ns = h.t_ns;
    let mut at = HEADER_LEN;
    f64s_at(b, at, &mut out.q, "q")?;
    at += 8 * n;
    f64s_at(b, at, &mut out.dq, "dq")?;
    at += 8 * n;
    f64s_at(b, at, &mut out.f, "f")?;
    at += 24;
    out.flags = u32_at(b, at);
    Ok(())
}

/// Decodes a `command` of `n` joints.
pub fn decode_command(b: &[u8], schema: u64, n: usize) -> Result<Command, DecodeError> {
    let h = check_header(b, KIND_COMMAND, schema, command_len(n))?;
    let mut tau = vec![0.0; n];
    f64s_at(b, HEADER_LEN, &mut tau, "tau")?;
    Ok(Command {
        k: h.k,
        t_ns: h.t_ns,
        tau,
        status: u32_at(b, HEADER_LEN + 8 * n),
    })
}

// ------------------------------------------------------------------------------------------
// Key expressions (PROTOCOL.md, "Key expressions").
// ------------------------------------------------------------------------------------------

/// Whether `id` is a valid single-chunk robot id (`[A-Za-z0-9_-]+`).
pub fn valid_robot_id(id: &str) -> bool {
    !id.is_empty()
        && id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

/// The key expressions of one robot.
#[derive(Debug, Clone)]
pub struct Keys {
    /// `preimpact/<robot>/sim/*`: everything the simulator publishes.
    pub sim_all: String,
    /// `preimpact/<robot>/sim/alive`: the simulator's liveliness token.
    pub sim_alive: String,
    /// `preimpact/<robot>/bridge/alive`: the bridge's liveliness token.
    pub bridge_alive: String,
    /// `preimpact/<robot>/bridge/command`.
    pub command: String,
    /// `preimpact/<robot>/bridge/control`.
    pub control: String,
}

impl Keys {
    /// The keys of robot `id` (checked by [`valid_robot_id`] beforehand).
    pub fn new(id: &str) -> Self {
        let base = format!("preimpact/{id}");
        Self {
            sim_all: format!("{base}/sim/*"),
            sim_alive: format!("{base}/sim/alive"),
            bridge_alive: format!("{base}/bridge/alive"),
            command: format!("{base}/bridge/command"),
            control: format!("{base}/bridge/control"),
        }
    }
}

// ------------------------------------------------------------------------------------------
// Control messages (PROTOCOL.md, "Control messages").
// ------------------------------------------------------------------------------------------

/// The simulator's states (PROTOCOL.md, "Simulator state machine").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SimState {
    /// Token declared, not configured.
    Alive,
    /// `configure` ACKed.
    Configured,
    /// `initialize` ACKed.
    Initialized,
    /// `start` ACKed: stepping.
    Running,
    /// The run ended.
    Stopped,
    /// The error superstate.
    Error,
}

impl std::fmt::Display for SimState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = match self {
            Self::Alive => "alive",
            Self::Configured => "configured",
            Self::Initialized => "initialized",
            Self::Running => "running",
            Self::Stopped => "stopped",
            Self::Error => "error",
        };
        f.write_str(s)
    }
}

/// A control operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Op {
    /// ALIVE → CONFIGURED.
    Configure,
    /// CONFIGURED → INITIALIZED.
    Initialize,
    /// INITIALIZED → RUNNING.
    Start,
    /// RUNNING → STOPPED.
    Stop,
    /// CONFIGURED | INITIALIZED | STOPPED | ERROR → ALIVE.
    Reset,
}

/// Pacing of a run (PROTOCOL.md, "Pacing").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Pacing {
    /// As fast as possible, lock-step.
    #[default]
    Afap,
    /// Absolute real-time schedule.
    Realtime,
}

/// The simulator-side timeouts sent in `configure`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SimTimeouts {
    /// Bound on the simulator's wait for `command k`, ns.
    pub command_ns: u64,
    /// Consecutive misses after which the simulator goes to ERROR.
    pub max_misses: u32,
}

/// The safe hold's parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SafeHoldMsg {
    /// D per joint, N·m·s/rad.
    pub damping: Vec<f64>,
}

/// The data `configure` carries beyond `seq`/`op`/`expect`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Configure {
    /// Protocol version, [`VERSION`].
    pub protocol: u16,
    /// Joint count.
    pub joints: usize,
    /// [`layout`] of `joints`.
    pub layout: String,
    /// [`schema_hex`] of the layout's hash.
    pub schema: String,
    /// Step, ns (> 0).
    pub step_ns: u64,
    /// Exchanges of the run (≥ 1).
    pub steps: u64,
    /// Pacing.
    pub pacing: Pacing,
    /// The simulator's timeouts.
    pub timeouts: SimTimeouts,
    /// The safe hold.
    pub safe_hold: SafeHoldMsg,
    /// Simulator-specific options.
    pub scene: serde_json::Value,
}

impl Configure {
    /// A `configure` for `joints` joints with the generated layout and hash.
    pub fn new(
        joints: usize,
        step_ns: u64,
        steps: u64,
        pacing: Pacing,
        timeouts: SimTimeouts,
        damping: Vec<f64>,
        scene: serde_json::Value,
    ) -> Self {
        Self {
            protocol: VERSION,
            joints,
            layout: layout(joints),
            schema: schema_hex(schema(joints)),
            step_ns,
            steps,
            pacing,
            timeouts,
            safe_hold: SafeHoldMsg { damping },
            scene,
        }
    }
}

/// A request on `bridge/control`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Request {
    /// Consecutive per bridge session, from 1.
    pub seq: u64,
    /// The operation.
    pub op: Op,
    /// The state the bridge believes the simulator is in.
    pub expect: SimState,
    /// `configure`'s data (flattened into the request).
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub configure: Option<Configure>,
}

/// A reply on `sim/reply`. Fields beyond the ones named here are ignored.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Reply {
    /// The request's `seq`.
    pub seq: u64,
    /// ACK or NACK.
    pub ack: bool,
    /// The simulator's state after the request.
    pub state: SimState,
    /// Why a NACK.
    #[serde(default)]
    pub reason: Option<String>,
    /// `initialize`: the initial positions.
    #[serde(default)]
    pub q: Option<Vec<f64>>,
    /// `initialize`: the initial velocities.
    #[serde(default)]
    pub dq: Option<Vec<f64>>,
    /// `initialize`: the initial time, ns.
    #[serde(default)]
    pub t_ns: Option<i64>,
    /// `stop`: the simulator's statistics.
    #[serde(default)]
    pub stats: Option<serde_json::Value>,
}

/// An unsolicited event on `sim/event`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Event {
    /// `error` or `stopped`.
    pub state: SimState,
    /// Why (error).
    #[serde(default)]
    pub reason: Option<String>,
    /// The step at which it happened.
    #[serde(default)]
    pub k: Option<u64>,
    /// The simulator's statistics (stopped).
    #[serde(default)]
    pub stats: Option<serde_json::Value>,
}

#[cfg(test)]
mod tests {
    use super::*;

    const N: usize = 7;

    fn state() -> State {
        State {
            k: 42,
            t_ns: 42_000_000,
            q: (0..N).map(|i| 0.1 * i as f64 - 0.3).collect(),
            dq: (0..N).map(|i| -0.01 * i as f64).collect(),
            f: [1.0, -2.0, 30.5],
            flags: FLAG_CONTACT | FLAG_HELD,
        }
    }

    fn encoded_state() -> Vec<u8> {
        let mut b = Vec::new();
        encode_state(&state(), schema(N), &mut b);
        b
    }

    #[test]
    fn fnv1a64_known_vectors() {
        // The published FNV-1a 64 test vectors.
        assert_eq!(fnv1a64(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a64(b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x85944171f73967e8);
    }

    #[test]
    fn layout_of_the_panda_is_the_documented_one() {
        assert_eq!(
            layout(7),
            "preimpact/1;state{k:u64,t_ns:i64,q:f64[7],dq:f64[7],f:f64[3],flags:u32,pad:u32};\
             command{k:u64,t_ns:i64,tau:f64[7],status:u32,pad:u32}"
        );
        assert_eq!(schema(7), fnv1a64(layout(7).as_bytes()));
        let hex = schema_hex(schema(7));
        assert_eq!(hex.len(), 18);
        assert!(hex.starts_with("0x"));
        assert!(hex[2..]
            .bytes()
            .all(|c| c.is_ascii_digit() || (b'a'..=b'f').contains(&c)));
        assert_ne!(schema(6), schema(7));
    }

    #[test]
    fn message_lengths_are_the_documented_ones() {
        assert_eq!(state_len(7), 176);
        assert_eq!(command_len(7), 96);
        assert_eq!(encoded_state().len(), 176);
        let mut b = Vec::new();
        encode_command(
            &Command {
                k: 1,
                t_ns: 2,
                tau: vec![0.0; 7],
                status: 0,
            },
            schema(7),
            &mut b,
        );
        assert_eq!(b.len(), 96);
    }

    #[test]
    fn state_round_trips() {
        let mut out = State::zeros(N);
        decode_state_into(&encoded_state(), schema(N), &mut out).expect("decodes");
        assert_eq!(out, state());
        // Header bytes as documented.
        let b = encoded_state();
        assert_eq!(&b[0..4], b"PIMP");
        assert_eq!(u16_at(&b, 4), 1);
        assert_eq!(u16_at(&b, 6), KIND_STATE);
        assert_eq!(u64_at(&b, 8), schema(N));
        assert_eq!(u64_at(&b, 16), 42);
        assert_eq!(u64_at(&b, 24), 42_000_000);
        assert_eq!(u32_at(&b, 168), FLAG_CONTACT | FLAG_HELD);
        assert_eq!(u32_at(&b, 172), 0);
    }

    #[test]
    fn command_round_trips() {
        let c = Command {
            k: u64::MAX,
            t_ns: -5,
            tau: (0..N).map(|i| i as f64 * 1.5 - 4.0).collect(),
            status: 3,
        };
        let mut b = Vec::new();
        encode_command(&c, schema(N), &mut b);
        assert_eq!(decode_command(&b, schema(N), N).expect("decodes"), c);
    }

    fn decode(b: &[u8]) -> Result<(), DecodeError> {
        decode_state_into(b, schema(N), &mut State::zeros(N))
    }

    #[test]
    fn short_and_long_messages_are_malformed() {
        let b = encoded_state();
        for len in [0, 4, 31, 32, 100, 175] {
            assert!(
                matches!(decode(&b[..len]), Err(DecodeError::Malformed(_))),
                "{len} bytes"
            );
        }
        let mut long = b.clone();
        long.push(0);
        assert!(matches!(decode(&long), Err(DecodeError::Malformed(_))));
    }

    #[test]
    fn bad_magic_version_kind_are_rejected() {
        let mut b = encoded_state();
        b[0] = b'X';
        assert!(matches!(decode(&b), Err(DecodeError::Malformed(_))));
        let mut b = encoded_state();
        b[4] = 2;
        assert!(matches!(decode(&b), Err(DecodeError::Malformed(_))));
        let mut b = encoded_state();
        b[6] = KIND_COMMAND as u8;
        assert_eq!(
            decode(&b),
            Err(DecodeError::Kind {
                expected: KIND_STATE,
                got: KIND_COMMAND
            })
        );
        // A command where a state is expected (and vice versa).
        let mut c = Vec::new();
        encode_command(
            &Command {
                k: 0,
                t_ns: 0,
                tau: vec![0.0; N],
                status: 0,
            },
            schema(N),
            &mut c,
        );
        assert!(matches!(decode(&c), Err(DecodeError::Kind { .. })));
        assert!(matches!(
            decode_command(&encoded_state(), schema(N), N),
            Err(DecodeError::Kind { .. })
        ));
    }

    #[test]
    fn non_finite_numbers_are_malformed() {
        for (at, v) in [
            (HEADER_LEN, f64::NAN),
            (HEADER_LEN + 8 * 8, f64::INFINITY),
            (HEADER_LEN + 8 * 14 + 16, f64::NEG_INFINITY),
        ] {
            let mut b = encoded_state();
            b[at..at + 8].copy_from_slice(&v.to_le_bytes());
            assert!(
                matches!(decode(&b), Err(DecodeError::Malformed(_))),
                "{v} at byte {at}"
            );
        }
        let mut c = Vec::new();
        encode_command(
            &Command {
                k: 0,
                t_ns: 0,
                tau: vec![f64::NAN; N],
                status: 0,
            },
            schema(N),
            &mut c,
        );
        assert!(matches!(
            decode_command(&c, schema(N), N),
            Err(DecodeError::Malformed(_))
        ));
    }

    #[test]
    fn wrong_schema_is_its_own_error() {
        let mut b = Vec::new();
        encode_state(&state(), schema(N) ^ 1, &mut b);
        assert_eq!(
            decode(&b),
            Err(DecodeError::Schema {
                expected: schema(N),
                got: schema(N) ^ 1
            })
        );
        // Another joint count: the schema, not the length, is reported.
        let mut six = State::zeros(6);
        six.k = 1;
        encode_state(&six, schema(6), &mut b);
        assert!(matches!(decode(&b), Err(DecodeError::Schema { .. })));
    }

    #[test]
    fn control_messages_serialize_as_documented() {
        let r = Request {
            seq: 3,
            op: Op::Start,
            expect: SimState::Initialized,
            configure: None,
        };
        assert_eq!(
            serde_json::to_value(&r).expect("json"),
            serde_json::json!({"seq": 3, "op": "start", "expect": "initialized"})
        );
        let c = Request {
            seq: 1,
            op: Op::Configure,
            expect: SimState::Alive,
            configure: Some(Configure::new(
                7,
                1_000_000,
                5000,
                Pacing::Afap,
                SimTimeouts {
                    command_ns: 200_000_000,
                    max_misses: 20,
                },
                vec![10.0, 10.0, 10.0, 10.0, 3.0, 3.0, 3.0],
                serde_json::json!({}),
            )),
        };
        let v = serde_json::to_value(&c).expect("json");
        assert_eq!(v["op"], "configure");
        assert_eq!(v["protocol"], 1);
        assert_eq!(v["joints"], 7);
        assert_eq!(v["layout"], layout(7));
        assert_eq!(v["schema"], schema_hex(schema(7)));
        assert_eq!(v["pacing"], "afap");
        assert_eq!(v["timeouts"]["command_ns"], 200_000_000);
        assert_eq!(v["safe_hold"]["damping"][4], 3.0);

        let reply: Reply = serde_json::from_str(
            r#"{"seq": 2, "ack": true, "state": "initialized", "q": [0,1], "dq": [0,0], "t_ns": 0, "extra": 1}"#,
        )
        .expect("reply");
        assert_eq!(reply.state, SimState::Initialized);
        assert_eq!(reply.q.as_deref(), Some(&[0.0, 1.0][..]));
        let nack: Reply = serde_json::from_str(
            r#"{"seq": 1, "ack": false, "state": "alive", "reason": "bridge not alive"}"#,
        )
        .expect("nack");
        assert!(!nack.ack);
        assert!(
            serde_json::from_str::<Reply>(r#"{"seq": 1, "ack": true, "state": "flying"}"#).is_err()
        );
        let e: Event = serde_json::from_str(r#"{"state": "error", "reason": "misses", "k": 12}"#)
            .expect("event");
        assert_eq!((e.state, e.k), (SimState::Error, Some(12)));
    }

    #[test]
    fn robot_ids_are_single_chunks() {
        assert!(valid_robot_id("panda0"));
        assert!(valid_robot_id("A-b_9"));
        for bad in ["", "a/b", "a*", "a b", "pända"] {
            assert!(!valid_robot_id(bad), "{bad:?}");
        }
        assert_eq!(Keys::new("p").sim_all, "preimpact/p/sim/*");
    }
}

//! The FMU's `documentation/index.html`, generated from the ONE variable table like the
//! `modelDescription.xml` (STYLE.md item 15: each FMU states its equations and variables).
//!
//! One self-contained page (inline CSS, no scripts, no external resources), well-formed XHTML so
//! that an XML parser reads it. Prose is written with `backticks` for code and escaped as a
//! whole; the variable and unit tables come from [`VARIABLES`] and the units of the XML.

use crate::description::{self, escape, Fmi};
use crate::variables::{
    guid, Causality, Kind, Vr, NOT_REPRODUCIBLE, PRECISE_DAMPING, PRECISE_STIFFNESS, VARIABLES,
};
use std::fmt::Write as _;

/// The files of `documentation/licenses/` besides the entry point: (name, what it covers).
pub const LICENSE_FILES: [(&str, &str); 2] = [
    ("LICENSE", "the FMU: its binaries, modelDescription.xml and documentation (Apache-2.0)"),
    (
        "LICENSE.franka_description",
        "resources/panda.urdf and the URDF built into the binaries, derived from Franka Robotics' franka_description (Apache-2.0)",
    ),
];

/// `documentation/licenses/license.txt`, the entry point FMI 3.0 §2.5 names for the licence
/// information of an FMU (FMI 2 FMUs carry the same folder): which file covers which part.
pub fn licenses_txt() -> String {
    let mut t = format!(
        "PreImpact.fmu {} - licences\n\n{}\n\n",
        env!("CARGO_PKG_VERSION"),
        crate::description::LICENSE
    );
    for (file, covers) in LICENSE_FILES {
        t.push_str(&format!("{file}: {covers}\n"));
    }
    t
}

/// The FMU's `documentation/index.html` for FMI `fmi_version` (3 documents the FMI 3.0
/// Co-Simulation FMU, anything else the FMI 2.0 one): what the controller computes, how to
/// drive it, its status behaviour, FMU states, units and the full variable table. Deterministic.
pub fn index_html(fmi_version: u32) -> String {
    let fmi = Fmi::from_major(fmi_version);
    let api = Api::new(fmi);
    let mut x = String::new();
    head(&mut x, fmi);
    what_it_computes(&mut x);
    how_to_use_it(&mut x, &api);
    status(&mut x, &api, fmi);
    fmu_states(&mut x, &api);
    units(&mut x);
    variables(&mut x, fmi);
    x.push_str("</body>\n</html>\n");
    x
}

/// The C names that differ between FMI 2 and FMI 3.
struct Api {
    v: &'static str,
    instantiate: &'static str,
    do_step: &'static str,
    start_time: &'static str,
    states: &'static str,
    on_discard: &'static str,
}

impl Api {
    fn new(fmi: Fmi) -> Api {
        match fmi {
            Fmi::V2 => Api {
                v: "fmi2",
                instantiate: "`fmi2Instantiate` (its `fmuResourceLocation`)",
                do_step: "fmi2DoStep",
                start_time: "the `startTime` of `fmi2SetupExperiment`",
                states: "`fmi2GetFMUstate`, `fmi2SetFMUstate`, `fmi2FreeFMUstate`, `fmi2SerializedFMUstateSize`, `fmi2SerializeFMUstate` and `fmi2DeSerializeFMUstate`",
                on_discard: "The instance is then in StepFailed: read the outputs (unchanged), restore an FMU state with `fmi2SetFMUstate`, `fmi2Reset` or `fmi2Terminate`.",
            },
            Fmi::V3 => Api {
                v: "fmi3",
                instantiate: "`fmi3InstantiateCoSimulation` (its `resourcePath`)",
                do_step: "fmi3DoStep",
                start_time: "the `startTime` of `fmi3EnterInitializationMode`",
                states: "`fmi3GetFMUState`, `fmi3SetFMUState`, `fmi3FreeFMUState`, `fmi3SerializedFMUStateSize`, `fmi3SerializeFMUState` and `fmi3DeserializeFMUState`",
                on_discard: "The instance stays in Step Mode: correct the inputs and call `fmi3DoStep` again from the same time, or restore an FMU state with `fmi3SetFMUState`.",
            },
        }
    }
}

const STYLE: &str = "body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;max-width:72em;margin:2em auto;padding:0 1em;line-height:1.45;color:#1b1f23}
h1{font-size:1.8em;margin-bottom:.2em}h2{border-bottom:1px solid #d0d7de;padding-bottom:.2em;margin-top:1.6em}
code{font-family:ui-monospace,'SFMono-Regular',Menlo,Consolas,monospace;font-size:.92em;background:#f3f4f6;padding:0 .25em;border-radius:3px}
table{border-collapse:collapse;width:100%;font-size:.9em}th,td{border:1px solid #d0d7de;padding:.25em .5em;text-align:left;vertical-align:top}
th{background:#f6f8fa}tr:nth-child(even) td{background:#fbfbfc}.lead{font-size:1.1em}.num{text-align:right}";

/// `text` escaped, with `backtick` spans as `<code>`.
fn inline(text: &str) -> String {
    text.split('`')
        .enumerate()
        .map(|(i, part)| {
            if i % 2 == 1 {
                format!("<code>{}</code>", escape(part))
            } else {
                escape(part)
            }
        })
        .collect()
}

fn h2(x: &mut String, id: &str, title: &str) {
    let _ = writeln!(x, "<h2 id=\"{id}\">{}</h2>", escape(title));
}

fn para(x: &mut String, text: &str) {
    let _ = writeln!(x, "<p>{}</p>", inline(text));
}

fn list(x: &mut String, tag: &str, items: &[String]) {
    let _ = writeln!(x, "<{tag}>");
    for item in items {
        let _ = writeln!(x, "  <li>{}</li>", inline(item));
    }
    let _ = writeln!(x, "</{tag}>");
}

fn numbers(values: &[f64]) -> String {
    let v: Vec<String> = values.iter().map(|v| v.to_string()).collect();
    format!("({})", v.join(", "))
}

fn head(x: &mut String, fmi: Fmi) {
    let title = format!(
        "{} — FMI {} Co-Simulation FMU",
        crate::MODEL_IDENTIFIER,
        fmi.version()
    );
    let _ = writeln!(
        x,
        "<!DOCTYPE html>\n<html xmlns=\"http://www.w3.org/1999/xhtml\" lang=\"en\">\n<head>\n<meta charset=\"utf-8\"/>\n<title>{t}</title>\n<style>\n{STYLE}\n</style>\n</head>\n<body>\n<h1>{t}</h1>",
        t = escape(&title)
    );
    let token = match fmi {
        Fmi::V2 => "guid",
        Fmi::V3 => "instantiationToken",
    };
    let _ = writeln!(
        x,
        "<p class=\"lead\">{}</p>",
        inline(&format!(
            "{}. Model identifier `{}`, {token} `{}`, generated by preimpact-fmu {} from the same variable table as this FMU's `modelDescription.xml`.",
            description::DESCRIPTION,
            crate::MODEL_IDENTIFIER,
            guid(),
            env!("CARGO_PKG_VERSION"),
        ))
    );
}

fn what_it_computes(x: &mut String) {
    h2(x, "controller", "What it computes");
    para(
        x,
        "The FMU is the preimpact controller of a torque-controlled 7-joint Franka Panda. It reads the measured joint positions `q` and velocities `dq` and commands the joint torques `tau`, so that the tool hits a surface at a planned point with a chosen peak force, after reconfiguring the arm for the impact. At every control tick (period `control_period`) it runs:",
    );
    list(
        x,
        "ol",
        &[
            "A strict hierarchical QP (HQP, eq. 1) for the joint velocity q̇*. Level 1: closed-loop inverse kinematics (CLIK, eq. 4), `min ‖J q̇ − (ẋ_d + K_p (x_d − x))‖²`, tracks the tool pose x_d of the impact-sequence planner, with the joint position and velocity limits as bounds.".into(),
            "Level 2, solved without changing level 1's optimum: the pre-impact reconfiguration β·(eq. 16) + α·(eq. 17). Eq. 16 maximises the linearised dynamic impact measure w(q) (eq. 12, normalised by its value when the pre-configuration switches on); eq. 17 keeps the joints near the middle of their ranges; a tiny velocity damping breaks ties. By default (`preconfiguration.formulation` = 0) level 2 keeps the optimum of the two and moves towards it by a Newton step along the null-space gradient, closed with `preconfiguration.time_constant` under `preconfiguration.velocity_budget`, so the reconfiguration is smooth and comes to rest; 1 is eq. 16 as the paper writes it, which runs on the velocity bounds and stops abruptly. Every level obeys the joint position, velocity, acceleration (`bounds.acceleration[i]`) and jerk (`bounds.jerk[i]`) bounds, libfranka's Panda limits by default. While `preconfigure` is true, β ramps to `beta` with a smoothstep over `ramp_time`, and back to 0 when it is false; `alpha` weighs eq. 17.".into(),
            "q̇* (output `dq_star`) is integrated into the joint reference q* (`q_star`).".into(),
            "Joint impedance with gravity compensation, eq. 5: τ = K_d (q̇* − q̇) + K_p (q* − q) + g(q).".into(),
            "Torque limits: τ is saturated at each joint's effort limit from the URDF and rate limited (1000 N·m/s per joint), so it never jumps.".into(),
        ],
    );
    para(
        x,
        "An impact sequence moves the tool to a pre-impact pose 3 cm above `impact.position` along `impact.normal`, dwells, approaches the surface at the speed the impact model (eq. 10, with `restitution`) needs for the impulse `impact.force` × `effective_duration`, presses, and retreats. `predicted_impulse` is the impulse eq. 10 predicts, `w` the measure at q*, `tool.position` and `tool.velocity` the measured tool motion.",
    );
}

fn how_to_use_it(x: &mut String, api: &Api) {
    h2(x, "usage", "How to use it");
    let p = |vr: Vr| vr.variable().name;
    list(
        x,
        "ul",
        &[
            format!(
                "Parameters (causality parameter, variability fixed) may be set after instantiation and in Initialization Mode. In Initialization Mode the outputs are calculated at the inputs and parameters set so far whenever one is read: τ = g(q) within the limits, q* = q; leaving Initialization Mode builds the controller with the same outputs. The robot description is the parameter `{}`: a path relative to the FMU's `resources/` directory (default `panda.urdf`, the shipped `resources/panda.urdf`), or an absolute path; the importer passes the resources directory to {}. Without a usable one (NULL, not a local `file:` URI, or a directory without the file) the default `panda.urdf` is the identical copy built into the binary.",
                p(Vr::Urdf),
                api.instantiate
            ),
            format!(
                "`{}` selects K_p and K_d of eq. 5: 0 the paper's (K_p = 10, K_d = 2 on every joint), 1 precise (the default; Franka's joint impedance example: K_p = {}, K_d = {}), 2 custom: `gains.stiffness[1]`…`[7]` and `gains.damping[1]`…`[7]`, whose start values are the precise preset.",
                p(Vr::Gains),
                numbers(&PRECISE_STIFFNESS),
                numbers(&PRECISE_DAMPING)
            ),
            format!(
                "Stepping: inputs set before a `{}` act during that step (held constant over it). Control ticks run at start + k·`control_period`, start being {}; a step [t, t + h) runs every tick in it, so any h > 0 works (`canHandleVariableCommunicationStepSize`): h = n·`control_period` runs n ticks, a shorter step may run none and the outputs hold. Outputs never depend directly on the inputs of the same instant.",
                api.do_step, api.start_time
            ),
            "Requesting an impact: set `impact.position`, `impact.normal` (normalised internally), `impact.force` (the desired peak force, ≥ 0) and `impact.repetitions` (≥ 1), then change the counter `impact.request` (increment it): each change starts one sequence of `impact.repetitions` impacts with the values of that moment. `phase` follows the planner: 0 hold, 1 to pre-impact, 2 dwell, 3 approach, 4 press, 5 retreat.".into(),
            "`preconfigure` switches the level-2 reconfiguration on or off at any step (smoothly, over `ramp_time`). `payload.mass` and `payload.com` declare a payload held by the tool.".into(),
            "`hqp_status[1]` and `hqp_status[2]` report each HQP level: 0 optimal, 1 infeasible, 2 iteration limit, 3 numerical error.".into(),
        ],
    );
}

fn status(x: &mut String, api: &Api, fmi: Fmi) {
    h2(x, "status", "Status and errors");
    let discard = match fmi {
        Fmi::V2 => "fmi2Discard",
        Fmi::V3 => "fmi3Discard",
    };
    list(
        x,
        "ul",
        &[
            format!(
                "Bad inputs: a non-finite input, `impact.force` < 0, `impact.repetitions` < 1, `impact.request` < 0, or inputs the controller rejects make `{}` return `{discard}`. No tick runs and nothing changes: the time, every output and the controller stay exactly as before the call, so correcting the inputs and repeating the step gives, bit for bit, the outputs the step would have given. {}",
                api.do_step, api.on_discard
            ),
            format!(
                "Parameters are fixed: setting one after initialization, or setting an output or `time`, is refused with `{}Error`, as are invalid parameters when Initialization Mode ends (e.g. `gains` not 0, 1 or 2, `control_period` ≤ 0, a URDF that does not load).",
                api.v
            ),
            format!(
                "A refused step (`{}Error`: a wrong communication point, a step size that is not finite and > 0, a step past the stop time or of more than 100 000 control ticks) sets τ to the hold torque (the last torque, rate limited towards gravity compensation at the last valid q*, within the limits), so that an importer that keeps applying τ applies no stale command; the instance then needs a reset or an FMU state.",
                api.v
            ),
            "Every refusal is logged with its reason (the variable, the value expected and the value received) under the standard's category of its status (`logStatusWarning`, `logStatusDiscard`, `logStatusError`); lifecycle messages go to `logEvents` when debug logging is on. With debug logging off, FMI 2.0 still reports Warning and worse, FMI 3.0 calls no logger at all. The licences are in `documentation/licenses/`, entry point `license.txt`.".into(),
        ],
    );
}

fn fmu_states(x: &mut String, api: &Api) {
    h2(x, "fmu-state", "FMU state");
    let not_reproducible: Vec<String> = NOT_REPRODUCIBLE
        .iter()
        .map(|vr| format!("`{}`", vr.variable().name))
        .collect();
    para(
        x,
        &format!(
            "The FMU can get, set and serialize its state: {}. A state holds everything that evolves (time, parameters, inputs, outputs, the controller and its planner); restoring it reproduces every later output bit for bit except {}. A serialized state is JSON tagged with its format and the FMU's GUID: a state from another build of the FMU is refused.",
            api.states,
            not_reproducible.join(", ")
        ),
    );
    para(
        x,
        "`compute_time` is the wall-clock time the last step spent in the controller: a diagnostic of speed that differs from run to run, and the one output that is not reproducible.",
    );
}

fn units(x: &mut String) {
    h2(x, "units", "Units");
    para(
        x,
        "Every unit is declared in the `UnitDefinitions` of `modelDescription.xml` by its SI base-unit exponents:",
    );
    x.push_str("<table>\n<tr><th>unit</th><th>in SI base units</th><th>used by</th></tr>\n");
    for (name, exponents, _) in description::used_units() {
        let mut si = Vec::new();
        for (symbol, e) in ["kg", "m", "s", "rad"].iter().zip(exponents) {
            match e {
                0 => {}
                1 => si.push((*symbol).to_owned()),
                e => si.push(format!(
                    "{symbol}<sup>{}</sup>",
                    e.to_string().replace('-', "−")
                )),
            }
        }
        let users: Vec<String> = VARIABLES
            .iter()
            .filter(|v| v.unit == Some(name))
            .map(|v| format!("<code>{}</code>", escape(v.name)))
            .collect();
        let _ = writeln!(
            x,
            "<tr><td><code>{}</code></td><td>{}</td><td>{}</td></tr>",
            escape(name),
            si.join("·"),
            users.join(", ")
        );
    }
    x.push_str("</table>\n");
}

fn variables(x: &mut String, fmi: Fmi) {
    h2(x, "variables", "Variables");
    let reference = match fmi {
        Fmi::V2 => "1-based index in `ModelVariables`",
        Fmi::V3 => "value reference",
    };
    para(
        x,
        &format!(
            "All {} variables, as in `modelDescription.xml` (vr: value reference; `ModelStructure` refers to a variable by its {reference}). Every output is calculated, has no direct dependency on the inputs, and is an initial unknown.",
            VARIABLES.len()
        ),
    );
    x.push_str("<table>\n<tr><th>name</th><th>vr</th><th>causality</th><th>variability</th><th>initial</th><th>type</th><th>unit</th><th>start</th><th>description</th></tr>\n");
    for v in VARIABLES {
        let start = description::start(&v.kind).map(|s| match v.kind {
            Kind::String(_) => format!("\"{s}\""),
            _ => s,
        });
        let cell = |s: Option<&str>| s.map(|s| format!("<code>{}</code>", escape(s)));
        let _ = writeln!(
            x,
            "<tr><td><code>{}</code></td><td class=\"num\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            escape(v.name),
            v.vr as u32,
            description::causality(v.causality),
            description::variability(v.variability),
            description::initial(v.initial).unwrap_or(""),
            description::type_name(&v.kind, fmi),
            cell(v.unit).unwrap_or_default(),
            cell(start.as_deref()).unwrap_or_default(),
            escape(v.description),
        );
    }
    x.push_str("</table>\n");
    let count = |c: Causality| VARIABLES.iter().filter(|v| v.causality == c).count();
    para(
        x,
        &format!(
            "{} inputs, {} outputs, {} parameters and the independent variable `time`.",
            count(Causality::Input),
            count(Causality::Output),
            count(Causality::Parameter)
        ),
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::description::tests::parse;

    /// Issue 9, item 11: `documentation/licenses/` had no entry point.
    #[test]
    fn the_licence_entry_point_names_every_licence_file() {
        let t = licenses_txt();
        for (file, _) in LICENSE_FILES {
            assert!(t.contains(&format!("{file}: ")), "{file}");
        }
        assert!(t.contains("Apache-2.0"));
    }

    #[test]
    fn the_page_is_well_formed_xhtml_and_self_contained() {
        for version in [2, 3] {
            let html = index_html(version);
            assert!(html.starts_with("<!DOCTYPE html>\n"));
            let (elements, _) = parse(&html);
            assert_eq!(elements[0].name, "html");
            assert_eq!(
                elements[0].get("xmlns"),
                Some("http://www.w3.org/1999/xhtml")
            );
            for e in &elements {
                assert!(
                    !["script", "link", "img", "iframe", "object"].contains(&e.name.as_str()),
                    "{}",
                    e.name
                );
                for key in ["src", "href"] {
                    assert_eq!(e.get(key), None, "{} has {key}", e.name);
                }
            }
            assert_eq!(html.matches("://").count(), 1, "only the XHTML namespace");
            assert!(!html.contains("url("), "no external CSS resources");
        }
    }

    #[test]
    fn every_variable_appears_with_its_row() {
        for (version, fmi) in [(2, Fmi::V2), (3, Fmi::V3)] {
            let html = index_html(version);
            let (elements, text) = parse(&html);
            let text = text.concat();
            let rows: Vec<_> = elements.iter().filter(|e| e.name == "tr").collect();
            assert_eq!(
                rows.len(),
                1 + description::used_units().count() + 1 + VARIABLES.len()
            );
            for v in VARIABLES {
                let row = format!(
                    "{}{}{}{}{}{}",
                    v.name,
                    v.vr as u32,
                    description::causality(v.causality),
                    description::variability(v.variability),
                    description::initial(v.initial).unwrap_or(""),
                    description::type_name(&v.kind, fmi),
                );
                assert!(text.contains(&row), "FMI {version}: row of {}", v.name);
                assert!(text.contains(v.description), "{}", v.name);
            }
            assert!(text.contains(&guid()));
            assert!(text.contains(&format!("FMI {}", fmi.version())));
        }
    }

    #[test]
    fn the_page_is_deterministic_and_names_the_version_specific_api() {
        assert_eq!(index_html(3), index_html(3));
        assert_eq!(index_html(2), index_html(2));
        let (two, three) = (index_html(2), index_html(3));
        assert!(two.contains("fmi2DoStep") && !two.contains("fmi3"));
        assert!(three.contains("fmi3DoStep") && !three.contains("fmi2"));
        assert!(three.contains("<td>Float64</td>") && two.contains("<td>Real</td>"));
        assert!(three.contains("fmi3SerializeFMUState"));
        assert!(two.contains("fmi2SerializeFMUstate"));
    }

    #[test]
    fn prose_is_escaped_and_code_spans_are_marked() {
        assert_eq!(inline("a < b `x&y` c"), "a &lt; b <code>x&amp;y</code> c");
        assert_eq!(numbers(&[600.0, 0.5]), "(600, 0.5)");
    }
}

//! The FMU's `modelDescription.xml`, FMI 2.0 and FMI 3.0 Co-Simulation, both derived from the
//! ONE variable table [`VARIABLES`] (DESIGN.md, "One variable table"; STYLE.md item 12).
//!
//! The two documents differ only where the standards do: FMI 2 wraps each variable in a
//! `<ScalarVariable>` with a `Real`/`Integer`/… child and refers to variables by their 1-based
//! index, FMI 3 writes `<Float64>`/`<Int32>`/… elements directly (a String's start value is a
//! `<Start value="…"/>` child) and refers to them by value reference. Everything else (root
//! attributes, units, log categories, default experiment, variable attributes) is written once.
//!
//! The controller is sampled: its outputs change only within a step, never directly with an
//! input, so every output has no direct dependencies (`dependencies=""`). Its initial values are
//! calculated from the inputs and the parameters when initialization ends, so as initial
//! unknowns they depend on every known (no `dependencies` attribute).

use crate::variables::{guid, Causality, Initial, Kind, Variability, Variable, UNITS, VARIABLES};
use std::fmt::Write as _;

/// `author` of `modelDescription.xml`.
pub const AUTHOR: &str = "The preimpact contributors";

/// `copyright` of `modelDescription.xml`.
pub const COPYRIGHT: &str = "Copyright 2026 The preimpact contributors";

/// `license` of `modelDescription.xml`: the SPDX identifiers, and where the texts are (the
/// FMI 3.0 §2.5 entry point `documentation/licenses/license.txt`,
/// [`crate::documentation::licenses_txt`]).
pub const LICENSE: &str = "Apache-2.0 (the FMU); resources/panda.urdf derives from franka_description, Apache-2.0. Texts: documentation/licenses/license.txt";

/// What the FMU is, in one sentence: its `description` attribute and its documentation's lead.
pub const DESCRIPTION: &str = "The preimpact controller: HQP pre-impact reconfiguration and joint impedance torque control of a Franka Panda";

/// The FMI version a document is written for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Fmi {
    V2,
    V3,
}

impl Fmi {
    /// `3` (or later) is FMI 3.0, anything else FMI 2.0.
    pub(crate) fn from_major(major: u32) -> Fmi {
        if major >= 3 {
            Fmi::V3
        } else {
            Fmi::V2
        }
    }

    /// The `fmiVersion` attribute.
    pub(crate) fn version(self) -> &'static str {
        match self {
            Fmi::V2 => "2.0",
            Fmi::V3 => "3.0",
        }
    }
}

/// Escapes the five XML special characters (text and attribute values alike).
pub(crate) fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

/// The `causality` attribute (the same words in FMI 2 and 3).
pub(crate) fn causality(c: Causality) -> &'static str {
    match c {
        Causality::Parameter => "parameter",
        Causality::Input => "input",
        Causality::Output => "output",
        Causality::Independent => "independent",
    }
}

/// The `variability` attribute (the same words in FMI 2 and 3).
pub(crate) fn variability(v: Variability) -> &'static str {
    match v {
        Variability::Fixed => "fixed",
        Variability::Discrete => "discrete",
        Variability::Continuous => "continuous",
    }
}

/// The `initial` attribute, if the row has one.
pub(crate) fn initial(i: Option<Initial>) -> Option<&'static str> {
    i.map(|i| match i {
        Initial::Exact => "exact",
        Initial::Calculated => "calculated",
    })
}

/// The type's element name: FMI 2's `Real`/`Integer` are FMI 3's `Float64`/`Int32`.
pub(crate) fn type_name(kind: &Kind, fmi: Fmi) -> &'static str {
    match (fmi, kind) {
        (Fmi::V3, Kind::Real(_)) => "Float64",
        (Fmi::V3, Kind::Integer(_)) => "Int32",
        _ => kind.type_name(),
    }
}

/// The start value as the XML writes it (unescaped), if the row has one. Reals use the
/// shortest representation that reads back to the same `f64`.
pub(crate) fn start(kind: &Kind) -> Option<String> {
    match *kind {
        Kind::Real(s) => s.map(|s| format!("{s:?}")),
        Kind::Integer(s) => s.map(|s| s.to_string()),
        Kind::Boolean(s) => s.map(|s| s.to_string()),
        Kind::String(s) => s.map(str::to_owned),
    }
}

/// The units of [`UNITS`] that some variable uses, with their SI base-unit exponents (kg, m, s, rad)
/// and quantity.
pub(crate) fn used_units() -> impl Iterator<Item = &'static (&'static str, [i32; 4], &'static str)>
{
    UNITS
        .iter()
        .filter(|(name, _, _)| VARIABLES.iter().any(|v| v.unit == Some(name)))
}

/// The FMI 2.0 Co-Simulation `modelDescription.xml`. `generation_date_and_time` must be ISO 8601
/// UTC (`2026-01-01T00:00:00Z`); it is an argument so that the output is deterministic.
pub fn model_description_fmi2(generation_date_and_time: &str) -> String {
    let mut x = header(Fmi::V2, generation_date_and_time);
    for (i, v) in VARIABLES.iter().enumerate() {
        let _ = write!(
            x,
            "    <!-- {} -->\n    <ScalarVariable{}>\n      <{}{}/>\n    </ScalarVariable>\n",
            i + 1,
            variable_attributes(v),
            type_name(&v.kind, Fmi::V2),
            value_attributes(v, Fmi::V2)
        );
    }
    x.push_str("  </ModelVariables>\n  <ModelStructure>\n    <Outputs>\n");
    for i in output_rows() {
        let _ = writeln!(x, r#"      <Unknown index="{}" dependencies=""/>"#, i + 1);
    }
    x.push_str("    </Outputs>\n    <InitialUnknowns>\n");
    for i in output_rows() {
        let _ = writeln!(x, r#"      <Unknown index="{}"/>"#, i + 1);
    }
    x.push_str("    </InitialUnknowns>\n  </ModelStructure>\n</fmiModelDescription>\n");
    x
}

/// The FMI 3.0 Co-Simulation `modelDescription.xml`, from the same table as
/// [`model_description_fmi2`]: `instantiationToken` is [`guid`], Real is `Float64`, Integer is
/// `Int32`. `generation_date_and_time` must be ISO 8601 UTC (`2026-01-01T00:00:00Z`).
pub fn model_description_fmi3(generation_date_and_time: &str) -> String {
    let mut x = header(Fmi::V3, generation_date_and_time);
    for v in VARIABLES {
        let ty = type_name(&v.kind, Fmi::V3);
        let attributes = variable_attributes(v);
        match v.kind {
            Kind::String(Some(s)) => {
                let _ = write!(
                    x,
                    "    <{ty}{attributes}>\n      <Start value=\"{}\"/>\n    </{ty}>\n",
                    escape(s)
                );
            }
            _ => {
                let _ = writeln!(x, "    <{ty}{attributes}{}/>", value_attributes(v, Fmi::V3));
            }
        }
    }
    x.push_str("  </ModelVariables>\n  <ModelStructure>\n");
    for i in output_rows() {
        let _ = writeln!(
            x,
            r#"    <Output valueReference="{}" dependencies=""/>"#,
            VARIABLES[i].vr as u32
        );
    }
    for i in output_rows() {
        let _ = writeln!(
            x,
            r#"    <InitialUnknown valueReference="{}"/>"#,
            VARIABLES[i].vr as u32
        );
    }
    x.push_str("  </ModelStructure>\n</fmiModelDescription>\n");
    x
}

/// Row indices of the outputs, in table order.
fn output_rows() -> impl Iterator<Item = usize> {
    (0..VARIABLES.len()).filter(|&i| VARIABLES[i].causality == Causality::Output)
}

/// Everything up to and including `<ModelVariables>`: root element, capabilities, units, log
/// categories and the default experiment.
fn header(fmi: Fmi, generation_date_and_time: &str) -> String {
    let (token, root_extra, capabilities) = match fmi {
        Fmi::V2 => (
            "guid",
            r#" numberOfEventIndicators="0""#,
            r#"canGetAndSetFMUstate="true" canSerializeFMUstate="true" canNotUseMemoryManagementFunctions="true""#,
        ),
        Fmi::V3 => (
            "instantiationToken",
            "",
            r#"canGetAndSetFMUState="true" canSerializeFMUState="true" hasEventMode="false" providesIntermediateUpdate="false" mightReturnEarlyFromDoStep="false""#,
        ),
    };
    let mut x = String::new();
    let _ = writeln!(x, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        x,
        r#"<fmiModelDescription fmiVersion="{version}" modelName="{id}" {token}="{guid}" description="{description}" author="{author}" version="{tool}" copyright="{copyright}" license="{license}" generationTool="preimpact-fmu {tool}" generationDateAndTime="{date}" variableNamingConvention="structured"{root_extra}>"#,
        version = fmi.version(),
        id = crate::MODEL_IDENTIFIER,
        guid = guid(),
        description = escape(DESCRIPTION),
        author = escape(AUTHOR),
        copyright = escape(COPYRIGHT),
        license = escape(LICENSE),
        tool = env!("CARGO_PKG_VERSION"),
        date = escape(generation_date_and_time),
    );
    let _ = writeln!(
        x,
        r#"  <CoSimulation modelIdentifier="{}" canHandleVariableCommunicationStepSize="true" {capabilities}/>"#,
        crate::MODEL_IDENTIFIER
    );
    x.push_str("  <UnitDefinitions>\n");
    for (name, exponents, _) in used_units() {
        let mut base = String::new();
        for (symbol, e) in ["kg", "m", "s", "rad"].iter().zip(exponents) {
            if *e != 0 {
                let _ = write!(base, r#" {symbol}="{e}""#);
            }
        }
        let _ = writeln!(
            x,
            r#"    <Unit name="{}"><BaseUnit{base}/></Unit>"#,
            escape(name)
        );
    }
    x.push_str("  </UnitDefinitions>\n");
    if fmi == Fmi::V3 {
        // FMI 3 variables name their unit through a declared type (as the Reference FMUs do;
        // rust-fmi 0.8 reads units only there).
        x.push_str("  <TypeDefinitions>\n");
        for (name, _, quantity) in used_units() {
            let _ = writeln!(
                x,
                r#"    <Float64Type name="{}" quantity="{}" unit="{}"/>"#,
                escape(quantity),
                escape(quantity),
                escape(name)
            );
        }
        x.push_str("  </TypeDefinitions>\n");
    }
    x.push_str("  <LogCategories>\n    <Category name=\"logStatusWarning\" description=\"Warnings\"/>\n    <Category name=\"logStatusDiscard\" description=\"Discarded steps\"/>\n    <Category name=\"logStatusError\" description=\"Errors\"/>\n    <Category name=\"logEvents\" description=\"Lifecycle events\"/>\n  </LogCategories>\n");
    x.push_str("  <DefaultExperiment startTime=\"0\" stopTime=\"1\" stepSize=\"0.001\"/>\n");
    x.push_str("  <ModelVariables>\n");
    x
}

/// ` name=… valueReference=… causality=… variability=…[ initial=…] description=…`: the
/// attributes FMI 2's `<ScalarVariable>` and FMI 3's type elements share.
fn variable_attributes(v: &Variable) -> String {
    let mut a = format!(
        r#" name="{}" valueReference="{}" causality="{}" variability="{}""#,
        escape(v.name),
        v.vr as u32,
        causality(v.causality),
        variability(v.variability)
    );
    if let Some(i) = initial(v.initial) {
        let _ = write!(a, r#" initial="{i}""#);
    }
    let _ = write!(a, r#" description="{}""#, escape(v.description));
    a
}

/// `[ unit=…][ start=…]` of the type element (FMI 3: `declaredType=…` instead of the unit; a
/// String's start is a child).
fn value_attributes(v: &Variable, fmi: Fmi) -> String {
    let mut a = String::new();
    if let Some(u) = v.unit {
        match fmi {
            Fmi::V2 => {
                let _ = write!(a, r#" unit="{}""#, escape(u));
            }
            Fmi::V3 => {
                let quantity = used_units()
                    .find(|(n, _, _)| *n == u)
                    .map_or(u, |(_, _, q)| q);
                let _ = write!(a, r#" declaredType="{}""#, escape(quantity));
            }
        }
    }
    let start_is_child = fmi == Fmi::V3 && matches!(v.kind, Kind::String(_));
    if let Some(s) = start(&v.kind).filter(|_| !start_is_child) {
        let _ = write!(a, r#" start="{}""#, escape(&s));
    }
    a
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::variables::{Vr, COUNT};
    use quick_xml::events::Event;
    use std::collections::{BTreeMap, HashSet};

    const DATE: &str = "2026-01-01T00:00:00Z";

    /// One element of a parsed document.
    #[derive(Debug)]
    pub(crate) struct Element {
        /// The names of the enclosing elements, outermost first.
        pub(crate) path: Vec<String>,
        /// Its name.
        pub(crate) name: String,
        /// Its attributes, unescaped.
        pub(crate) attributes: BTreeMap<String, String>,
    }

    impl Element {
        pub(crate) fn parent(&self) -> &str {
            self.path.last().map_or("", String::as_str)
        }

        pub(crate) fn get(&self, key: &str) -> Option<&str> {
            self.attributes.get(key).map(String::as_str)
        }
    }

    /// Every element of `xml` in document order, and its text content (unescaped, one string
    /// per text node), checking on the way that the document is well formed.
    pub(crate) fn parse(xml: &str) -> (Vec<Element>, Vec<String>) {
        let mut reader = quick_xml::Reader::from_str(xml);
        reader.config_mut().check_end_names = true;
        let (mut elements, mut text, mut path) = (Vec::new(), Vec::new(), Vec::<String>::new());
        loop {
            let event = reader.read_event().expect("well-formed XML");
            match &event {
                Event::Start(e) | Event::Empty(e) => {
                    let name = String::from_utf8(e.name().as_ref().to_vec()).expect("utf8");
                    let mut attributes = BTreeMap::new();
                    for a in e.attributes() {
                        let a = a.expect("well-formed attribute");
                        let key = String::from_utf8(a.key.as_ref().to_vec()).expect("utf8");
                        let value = a.unescape_value().expect("known entities").into_owned();
                        assert!(
                            attributes.insert(key, value).is_none(),
                            "duplicate attribute"
                        );
                    }
                    elements.push(Element {
                        path: path.clone(),
                        name: name.clone(),
                        attributes,
                    });
                    if matches!(event, Event::Start(_)) {
                        path.push(name);
                    }
                }
                Event::End(_) => {
                    path.pop().expect("balanced elements");
                }
                Event::Text(t) => text.push(t.decode().expect("utf8").into_owned()),
                Event::GeneralRef(r) => {
                    let name = r.decode().expect("utf8");
                    let c = match name.as_ref() {
                        "amp" => "&",
                        "lt" => "<",
                        "gt" => ">",
                        "quot" => "\"",
                        "apos" => "'",
                        other => panic!("unknown entity &{other};"),
                    };
                    text.push(c.to_owned());
                }
                Event::Eof => break,
                _ => {}
            }
        }
        assert!(path.is_empty(), "unclosed elements {path:?}");
        (elements, text)
    }

    /// (valueReference, type element, name) of every variable of an FMI 2 or FMI 3 document,
    /// checking that it is well formed on the way.
    pub(crate) fn parse_variables(xml: &str) -> Vec<(u32, String, String)> {
        let (elements, _) = parse(xml);
        let mut out = Vec::new();
        for (k, e) in elements.iter().enumerate() {
            let holder = match (e.parent(), e.name.as_str()) {
                // FMI 2: the attributes are the ScalarVariable's, the type is its child.
                ("ScalarVariable", _) => &elements[k - 1],
                // FMI 3: the type element is the variable.
                ("ModelVariables", "ScalarVariable") => continue,
                ("ModelVariables", _) => e,
                _ => continue,
            };
            let vr = holder.get("valueReference").expect("valueReference");
            out.push((
                vr.parse().expect("vr"),
                e.name.clone(),
                holder.get("name").expect("name").to_owned(),
            ));
        }
        out
    }

    /// The FMI 3 variable elements, by value reference.
    fn fmi3_variables(elements: &[Element]) -> BTreeMap<u32, &Element> {
        elements
            .iter()
            .filter(|e| e.parent() == "ModelVariables")
            .map(|e| (e.get("valueReference").unwrap().parse().unwrap(), e))
            .collect()
    }

    fn check_lists_every_variable_once(xml: &str, fmi: Fmi) {
        let vars = parse_variables(xml);
        assert_eq!(vars.len(), VARIABLES.len());
        let vrs: HashSet<_> = vars.iter().map(|(vr, _, _)| *vr).collect();
        assert_eq!(vrs.len(), VARIABLES.len(), "each value reference once");
        for (vr, ty, name) in &vars {
            let v = Vr::from_u32(*vr)
                .expect("vr of the XML is in the table")
                .variable();
            assert_eq!(v.name, name);
            assert_eq!(type_name(&v.kind, fmi), ty);
        }
    }

    #[test]
    fn fmi2_is_well_formed_and_lists_every_variable_once() {
        let xml = model_description_fmi2(DATE);
        check_lists_every_variable_once(&xml, Fmi::V2);
        assert!(xml.contains(r#"fmiVersion="2.0""#));
        assert!(xml.contains(r#"generationDateAndTime="2026-01-01T00:00:00Z""#));
        assert!(xml.contains(&format!(r#"guid="{}""#, guid())));
        assert!(xml.contains(r#"canGetAndSetFMUstate="true" canSerializeFMUstate="true""#));
        for (name, _, _) in UNITS {
            assert!(xml.contains(&format!(r#"<Unit name="{name}">"#)), "{name}");
        }
        assert_eq!(xml, model_description_fmi2(DATE), "deterministic");
    }

    #[test]
    fn fmi2_lists_every_output_in_outputs_and_initial_unknowns() {
        let xml = model_description_fmi2(DATE);
        let (elements, _) = parse(&xml);
        for list in ["Outputs", "InitialUnknowns"] {
            let listed: Vec<usize> = elements
                .iter()
                .filter(|e| e.parent() == list)
                .map(|e| e.get("index").unwrap().parse::<usize>().unwrap() - 1)
                .collect();
            assert_eq!(listed, output_rows().collect::<Vec<_>>(), "{list}");
            let with_dependencies = elements
                .iter()
                .filter(|e| e.parent() == list && e.get("dependencies") == Some(""))
                .count();
            let expected = if list == "Outputs" { listed.len() } else { 0 };
            assert_eq!(with_dependencies, expected, "{list}");
        }
    }

    #[test]
    fn fmi3_is_well_formed_and_lists_every_variable_once() {
        let xml = model_description_fmi3(DATE);
        check_lists_every_variable_once(&xml, Fmi::V3);
        let (elements, _) = parse(&xml);
        let root = &elements[0];
        assert_eq!(root.name, "fmiModelDescription");
        assert_eq!(root.get("fmiVersion"), Some("3.0"));
        assert_eq!(root.get("modelName"), Some(crate::MODEL_IDENTIFIER));
        assert_eq!(root.get("instantiationToken"), Some(guid().as_str()));
        assert_eq!(root.get("generationDateAndTime"), Some(DATE));
        assert_eq!(root.get("variableNamingConvention"), Some("structured"));
        assert_eq!(root.get("guid"), None);
        let cs: Vec<_> = elements
            .iter()
            .filter(|e| e.name == "CoSimulation")
            .collect();
        assert_eq!(cs.len(), 1);
        for (key, value) in [
            ("modelIdentifier", crate::MODEL_IDENTIFIER),
            ("canHandleVariableCommunicationStepSize", "true"),
            ("canGetAndSetFMUState", "true"),
            ("canSerializeFMUState", "true"),
            ("hasEventMode", "false"),
            ("providesIntermediateUpdate", "false"),
        ] {
            assert_eq!(cs[0].get(key), Some(value), "{key}");
        }
        // FMI 2 spellings and attributes FMI 3 does not have.
        for key in ["canGetAndSetFMUstate", "canNotUseMemoryManagementFunctions"] {
            assert_eq!(cs[0].get(key), None, "{key}");
        }
        let units: Vec<_> = elements
            .iter()
            .filter(|e| e.parent() == "UnitDefinitions")
            .map(|e| e.get("name").unwrap())
            .collect();
        assert_eq!(units, used_units().map(|(n, _, _)| *n).collect::<Vec<_>>());
        assert_eq!(
            elements.iter().filter(|e| e.name == "BaseUnit").count(),
            units.len()
        );
        assert_eq!(xml, model_description_fmi3(DATE), "deterministic");
        assert_ne!(xml, model_description_fmi3("2026-01-02T00:00:00Z"));
    }

    #[test]
    fn fmi3_model_structure_lists_every_output_and_nothing_else() {
        let xml = model_description_fmi3(DATE);
        let (elements, _) = parse(&xml);
        let outputs: Vec<u32> = VARIABLES
            .iter()
            .filter(|v| v.causality == Causality::Output)
            .map(|v| v.vr as u32)
            .collect();
        assert!(!outputs.is_empty());
        let structure: Vec<_> = elements
            .iter()
            .filter(|e| e.parent() == "ModelStructure")
            .collect();
        for kind in ["Output", "InitialUnknown"] {
            let listed: Vec<u32> = structure
                .iter()
                .filter(|e| e.name == kind)
                .map(|e| e.get("valueReference").unwrap().parse().unwrap())
                .collect();
            assert_eq!(listed, outputs, "{kind}");
        }
        assert_eq!(structure.len(), 2 * outputs.len(), "nothing else");
        for e in &structure {
            // Sampled outputs: no direct feedthrough; initially they depend on every known.
            let expected = (e.name == "Output").then_some("");
            assert_eq!(e.get("dependencies"), expected, "{e:?}");
            assert_eq!(e.get("dependenciesKind"), None);
        }
    }

    #[test]
    fn fmi3_variables_follow_the_fmi3_rules() {
        let xml = model_description_fmi3(DATE);
        let (elements, _) = parse(&xml);
        let vars = fmi3_variables(&elements);
        assert_eq!(vars.len() as u32, COUNT);
        // FMI 3: a variable's unit is that of its declared type.
        let types: std::collections::HashMap<_, _> = elements
            .iter()
            .filter(|t| t.name == "Float64Type")
            .map(|t| (t.get("name").unwrap(), t.get("unit").unwrap()))
            .collect();
        assert_eq!(
            types.len(),
            used_units().count(),
            "one Float64Type per used unit"
        );
        let units: HashSet<_> = used_units().map(|(n, _, _)| *n).collect();
        let mut independent = 0;
        // The Start children of the String variables, in document order.
        let string_starts: Vec<_> = elements
            .iter()
            .filter(|c| c.name == "Start" && c.parent() == "String")
            .collect();
        let mut strings_seen = 0;
        for (vr, e) in &vars {
            let v = Vr::from_u32(*vr).unwrap().variable();
            let (causality, variability, initial) = (
                e.get("causality").expect("causality"),
                e.get("variability").expect("variability"),
                e.get("initial"),
            );
            let start = match e.name.as_str() {
                "String" => {
                    assert_eq!(
                        e.get("start"),
                        None,
                        "{}: a String's start is a child",
                        v.name
                    );
                    strings_seen += 1;
                    string_starts
                        .get(strings_seen - 1)
                        .unwrap_or_else(|| panic!("{}: no Start child", v.name))
                        .get("value")
                }
                _ => e.get("start"),
            };
            let float = e.name == "Float64";
            assert!(
                ["Float64", "Int32", "Boolean", "String"].contains(&e.name.as_str()),
                "{}",
                e.name
            );
            // 'continuous' only for floats; Int32, Boolean and String are discrete or fixed.
            assert!(
                float || ["discrete", "fixed"].contains(&variability),
                "{}",
                v.name
            );
            match causality {
                "independent" => {
                    independent += 1;
                    assert!(float && variability == "continuous", "{}", v.name);
                    assert_eq!((initial, start), (None, None), "{}", v.name);
                }
                "input" => {
                    assert!(
                        ["discrete", "continuous"].contains(&variability),
                        "{}",
                        v.name
                    );
                    assert_eq!(initial, None, "{}: an input's start is used", v.name);
                    assert!(start.is_some(), "{}: inputs need a start", v.name);
                }
                "parameter" => {
                    assert_eq!(
                        (variability, initial),
                        ("fixed", Some("exact")),
                        "{}",
                        v.name
                    );
                    assert!(start.is_some(), "{}: exact needs a start", v.name);
                }
                "output" => {
                    assert_eq!(initial, Some("calculated"), "{}", v.name);
                    assert_eq!(start, None, "{}: calculated forbids a start", v.name);
                }
                other => panic!("causality {other} of {}", v.name),
            }
            assert_eq!(
                e.get("unit"),
                None,
                "{}: FMI 3 units go through declaredType",
                v.name
            );
            match e.get("declaredType").map(|t| types[t]) {
                Some(u) => {
                    assert!(float && units.contains(u), "unit {u} of {}", v.name);
                    assert_eq!(v.unit, Some(u), "{}", v.name);
                }
                None => assert_eq!(v.unit, None, "{}", v.name),
            }
            // Values are written as the table holds them.
            assert_eq!(
                start.map(str::to_owned),
                super::start(&v.kind),
                "{}",
                v.name
            );
            assert_eq!(e.get("description"), Some(v.description));
        }
        assert_eq!(independent, 1, "exactly one independent variable");
        assert_eq!(
            strings_seen,
            string_starts.len(),
            "one Start per String variable"
        );
        assert_eq!(vars[&(Vr::Time as u32)].get("name"), Some("time"));
    }

    #[test]
    fn reals_round_trip_through_the_xml() {
        for v in VARIABLES {
            if let (Kind::Real(Some(x)), Some(s)) = (v.kind, start(&v.kind)) {
                assert_eq!(
                    s.parse::<f64>().unwrap().to_bits(),
                    x.to_bits(),
                    "{}",
                    v.name
                );
            }
        }
    }

    #[test]
    fn both_versions_share_everything_but_the_version_specific_parts() {
        let (two, three) = (model_description_fmi2(DATE), model_description_fmi3(DATE));
        let section = |xml: &str, tag: &str| {
            let open = format!("<{tag}>");
            let close = format!("</{tag}>");
            xml[xml.find(&open).unwrap()..xml.find(&close).unwrap()].to_owned()
        };
        for tag in ["UnitDefinitions", "LogCategories"] {
            assert_eq!(section(&two, tag), section(&three, tag), "{tag}");
        }
        assert_eq!(Fmi::from_major(2), Fmi::V2);
        assert_eq!(Fmi::from_major(3), Fmi::V3);
    }

    /// Issue 9, item 11: the root element carried no author, version, copyright or license.
    #[test]
    fn both_versions_carry_author_version_copyright_and_license() {
        for xml in [model_description_fmi2(DATE), model_description_fmi3(DATE)] {
            let (elements, _) = parse(&xml);
            let root = &elements[0];
            assert_eq!(root.name, "fmiModelDescription");
            assert_eq!(root.get("author"), Some(AUTHOR));
            assert_eq!(root.get("version"), Some(env!("CARGO_PKG_VERSION")));
            assert_eq!(root.get("copyright"), Some(COPYRIGHT));
            let license = root.get("license").unwrap();
            assert!(
                license.contains("Apache-2.0")
                    && license.contains("documentation/licenses/license.txt")
            );
        }
    }

    #[test]
    fn escape_covers_the_special_characters() {
        assert_eq!(
            escape(r#"a<b>&"c"'d'"#),
            "a&lt;b&gt;&amp;&quot;c&quot;&apos;d&apos;"
        );
        assert_eq!(escape("τ = K_p (q* − q)"), "τ = K_p (q* − q)");
    }
}

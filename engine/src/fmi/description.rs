//! `modelDescription.xml`, FMI 2.0 and 3.0, read into one shape: what the master needs to
//! instantiate, step and map an FMU (its identity, its co-simulation capabilities, its scalar
//! variables with causality, variability, type and unit). Every error names the file, line and
//! column and says what to do; the two versions' differences (FMI 2.0's `<ScalarVariable>`
//! with a typed child, FMI 3.0's typed elements; `guid` against `instantiationToken`) stay in
//! here.

use roxmltree::{Document, Node};

use super::FmiError;

/// The largest `modelDescription.xml` read (bytes): generated descriptions of large models
/// run to tens of megabytes; more than this is not a description.
pub const MAX_DESCRIPTION_BYTES: u64 = 64 << 20;

/// The FMI major versions laneplay masters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FmiVersion {
    V2,
    V3,
}

impl FmiVersion {
    /// The folder of `binaries/` holding the Linux x86-64 library (FMI 2.0 §2.3, FMI 3.0 §2.5.1.1).
    pub fn linux_platform(self) -> &'static str {
        match self {
            FmiVersion::V2 => "linux64",
            FmiVersion::V3 => "x86_64-linux",
        }
    }
}

impl std::fmt::Display for FmiVersion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            FmiVersion::V2 => "FMI 2.0",
            FmiVersion::V3 => "FMI 3.0",
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Causality {
    Parameter,
    CalculatedParameter,
    StructuralParameter,
    Input,
    Output,
    Local,
    Independent,
}

impl Causality {
    fn parse(s: &str) -> Option<Causality> {
        Some(match s {
            "parameter" => Causality::Parameter,
            "calculatedParameter" => Causality::CalculatedParameter,
            "structuralParameter" => Causality::StructuralParameter,
            "input" => Causality::Input,
            "output" => Causality::Output,
            "local" => Causality::Local,
            "independent" => Causality::Independent,
            _ => return None,
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            Causality::Parameter => "parameter",
            Causality::CalculatedParameter => "calculatedParameter",
            Causality::StructuralParameter => "structuralParameter",
            Causality::Input => "input",
            Causality::Output => "output",
            Causality::Local => "local",
            Causality::Independent => "independent",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variability {
    Constant,
    Fixed,
    Tunable,
    Discrete,
    Continuous,
}

impl Variability {
    fn parse(s: &str) -> Option<Variability> {
        Some(match s {
            "constant" => Variability::Constant,
            "fixed" => Variability::Fixed,
            "tunable" => Variability::Tunable,
            "discrete" => Variability::Discrete,
            "continuous" => Variability::Continuous,
            _ => return None,
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            Variability::Constant => "constant",
            Variability::Fixed => "fixed",
            Variability::Tunable => "tunable",
            Variability::Discrete => "discrete",
            Variability::Continuous => "continuous",
        }
    }
}

/// A variable's type, as far as the master reads and writes it. FMI 2.0's `Real` is FMI 3.0's
/// `Float64`; its `Integer` is `Int32`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VarType {
    Float64,
    Int32,
    Boolean,
    /// Any other type (`String`, `Enumeration`, `Float32`, `Int8`, `Binary`, `Clock`, ...):
    /// listed, never mapped.
    Other(&'static str),
}

impl VarType {
    pub fn name(self, version: FmiVersion) -> &'static str {
        match (self, version) {
            (VarType::Float64, FmiVersion::V2) => "Real",
            (VarType::Float64, FmiVersion::V3) => "Float64",
            (VarType::Int32, FmiVersion::V2) => "Integer",
            (VarType::Int32, FmiVersion::V3) => "Int32",
            (VarType::Boolean, _) => "Boolean",
            (VarType::Other(name), _) => name,
        }
    }
}

/// One scalar variable.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    pub name: String,
    pub value_reference: u32,
    pub causality: Causality,
    pub variability: Variability,
    pub kind: VarType,
    /// Its own `unit`, else its declared type's.
    pub unit: Option<String>,
    /// `start` as written.
    pub start: Option<String>,
    /// FMI 3.0 arrays (`<Dimension>`): listed, never mapped.
    pub is_array: bool,
    /// Where it is declared (line, column), for errors about it.
    pub line: u32,
    pub column: u32,
}

/// `<CoSimulation>`.
#[derive(Debug, Clone, PartialEq)]
pub struct CoSimulation {
    pub model_identifier: String,
    pub can_handle_variable_step: bool,
    pub fixed_internal_step: Option<f64>,
    pub needs_execution_tool: bool,
}

/// `<DefaultExperiment>`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DefaultExperiment {
    pub start_time: Option<f64>,
    pub stop_time: Option<f64>,
    pub tolerance: Option<f64>,
    pub step_size: Option<f64>,
}

/// What a `modelDescription.xml` says, as the master uses it.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelDescription {
    pub version: FmiVersion,
    /// `fmiVersion` as written ("2.0", "3.0", "3.0.1").
    pub fmi_version: String,
    pub model_name: String,
    /// FMI 2.0's `guid`, FMI 3.0's `instantiationToken`: instantiation checks it.
    pub token: String,
    pub generation_tool: Option<String>,
    pub co_simulation: Option<CoSimulation>,
    pub model_exchange: bool,
    pub scheduled_execution: bool,
    pub default_experiment: DefaultExperiment,
    pub variables: Vec<Variable>,
}

impl ModelDescription {
    /// The variable named `name`.
    pub fn variable(&self, name: &str) -> Option<&Variable> {
        self.variables.iter().find(|v| v.name == name)
    }

    /// The interfaces it offers, for a refusal that says what it has.
    pub fn interfaces(&self) -> String {
        let mut has = Vec::new();
        if self.model_exchange {
            has.push("model exchange");
        }
        if self.co_simulation.is_some() {
            has.push("co-simulation");
        }
        if self.scheduled_execution {
            has.push("scheduled execution");
        }
        if has.is_empty() {
            "no interface".into()
        } else {
            has.join(" and ")
        }
    }
}

struct Reader<'a, 'input> {
    doc: &'a Document<'input>,
    file: &'a str,
}

type Result<T> = std::result::Result<T, FmiError>;

impl<'a, 'input> Reader<'a, 'input> {
    fn error_at(&self, pos: usize, message: String, help: Option<&str>) -> FmiError {
        let p = self.doc.text_pos_at(pos);
        FmiError::Description {
            file: self.file.to_string(),
            line: p.row,
            column: p.col,
            message,
            help: help.map(str::to_string),
        }
    }

    fn error(&self, node: Node, message: String, help: Option<&str>) -> FmiError {
        self.error_at(node.range().start, message, help)
    }

    /// An attribute that must be there.
    fn required(&self, node: Node<'a, 'input>, name: &str) -> Result<&'a str> {
        node.attribute(name).ok_or_else(|| {
            self.error(
                node,
                format!("<{}> has no `{name}` attribute", node.tag_name().name()),
                Some("the FMI standard requires it; re-export the FMU with its tool"),
            )
        })
    }

    fn number(&self, node: Node<'a, 'input>, name: &str) -> Result<Option<f64>> {
        let Some(attr) = node.attributes().find(|a| a.name() == name) else {
            return Ok(None);
        };
        match attr.value().trim().parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(Some(v)),
            _ => Err(self.error_at(
                attr.range_value().start,
                format!(
                    "<{}> {name}=\"{}\" is not a finite number",
                    node.tag_name().name(),
                    attr.value()
                ),
                None,
            )),
        }
    }

    fn flag(&self, node: Node<'a, 'input>, name: &str) -> Result<bool> {
        let Some(attr) = node.attributes().find(|a| a.name() == name) else {
            return Ok(false);
        };
        match attr.value() {
            "true" | "1" => Ok(true),
            "false" | "0" => Ok(false),
            other => Err(self.error_at(
                attr.range_value().start,
                format!(
                    "<{}> {name}=\"{other}\" is not true or false",
                    node.tag_name().name()
                ),
                None,
            )),
        }
    }
}

fn elements<'a, 'input>(node: Node<'a, 'input>) -> impl Iterator<Item = Node<'a, 'input>> {
    node.children().filter(|c| c.is_element())
}

fn child<'a, 'input>(node: Node<'a, 'input>, name: &str) -> Option<Node<'a, 'input>> {
    elements(node).find(|c| c.tag_name().name() == name)
}

/// Reads `text`, the `modelDescription.xml` of the FMU at `file` (for errors: "car.fmu!modelDescription.xml").
pub fn parse(text: &str, file: &str) -> Result<ModelDescription> {
    let doc = Document::parse(text).map_err(|e| {
        let p = e.pos();
        FmiError::Description {
            file: file.to_string(),
            line: p.row,
            column: p.col,
            message: format!("not well-formed XML: {e}"),
            help: Some("the FMU's modelDescription.xml is damaged; re-export the FMU".into()),
        }
    })?;
    let r = Reader { doc: &doc, file };
    let root = doc.root_element();
    if root.tag_name().name() != "fmiModelDescription" {
        return Err(r.error(
            root,
            format!(
                "the root element is <{}>, not <fmiModelDescription>",
                root.tag_name().name()
            ),
            Some("this is not an FMI model description"),
        ));
    }
    let fmi_version = r.required(root, "fmiVersion")?;
    let version = match fmi_version.split('.').next() {
        Some("2") => FmiVersion::V2,
        Some("3") => FmiVersion::V3,
        _ => {
            return Err(r.error(
                root,
                format!("fmiVersion=\"{fmi_version}\": laneplay masters FMI 2.0 and 3.0 only"),
                Some("export the model as an FMI 2.0 or 3.0 co-simulation FMU"),
            ));
        }
    };
    let model_name = r.required(root, "modelName")?.to_string();
    let token = match version {
        FmiVersion::V2 => r.required(root, "guid")?,
        FmiVersion::V3 => r.required(root, "instantiationToken")?,
    }
    .to_string();
    let co_simulation = match child(root, "CoSimulation") {
        None => None,
        Some(cs) => Some(CoSimulation {
            model_identifier: r.required(cs, "modelIdentifier")?.to_string(),
            can_handle_variable_step: r.flag(cs, "canHandleVariableCommunicationStepSize")?,
            fixed_internal_step: r.number(cs, "fixedInternalStepSize")?,
            needs_execution_tool: r.flag(cs, "needsExecutionTool")?,
        }),
    };
    let default_experiment = match child(root, "DefaultExperiment") {
        None => DefaultExperiment::default(),
        Some(e) => DefaultExperiment {
            start_time: r.number(e, "startTime")?,
            stop_time: r.number(e, "stopTime")?,
            tolerance: r.number(e, "tolerance")?,
            step_size: r.number(e, "stepSize")?,
        },
    };
    let units = declared_units(root, version);
    let variables = match child(root, "ModelVariables") {
        None => Vec::new(),
        Some(mv) => variables(&r, mv, version, &units)?,
    };
    Ok(ModelDescription {
        version,
        fmi_version: fmi_version.to_string(),
        model_name,
        token,
        generation_tool: root.attribute("generationTool").map(str::to_string),
        co_simulation,
        model_exchange: child(root, "ModelExchange").is_some(),
        scheduled_execution: child(root, "ScheduledExecution").is_some(),
        default_experiment,
        variables,
    })
}

/// Type name -> unit, from `<TypeDefinitions>`.
fn declared_units(root: Node, version: FmiVersion) -> Vec<(String, String)> {
    let Some(defs) = child(root, "TypeDefinitions") else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for t in elements(defs) {
        let Some(name) = t.attribute("name") else { continue };
        let unit = match version {
            // <SimpleType name="Position"><Real unit="m"/></SimpleType>
            FmiVersion::V2 => elements(t).find_map(|c| c.attribute("unit")),
            // <Float64Type name="Position" unit="m"/>
            FmiVersion::V3 => t.attribute("unit"),
        };
        if let Some(unit) = unit {
            out.push((name.to_string(), unit.to_string()));
        }
    }
    out
}

fn var_type(tag: &str) -> VarType {
    match tag {
        "Real" | "Float64" => VarType::Float64,
        "Integer" | "Int32" => VarType::Int32,
        "Boolean" => VarType::Boolean,
        "String" => VarType::Other("String"),
        "Enumeration" => VarType::Other("Enumeration"),
        "Float32" => VarType::Other("Float32"),
        "Int8" => VarType::Other("Int8"),
        "UInt8" => VarType::Other("UInt8"),
        "Int16" => VarType::Other("Int16"),
        "UInt16" => VarType::Other("UInt16"),
        "UInt32" => VarType::Other("UInt32"),
        "Int64" => VarType::Other("Int64"),
        "UInt64" => VarType::Other("UInt64"),
        "Binary" => VarType::Other("Binary"),
        "Clock" => VarType::Other("Clock"),
        _ => VarType::Other("unknown"),
    }
}

fn variables(
    r: &Reader,
    list: Node,
    version: FmiVersion,
    units: &[(String, String)],
) -> Result<Vec<Variable>> {
    let mut out: Vec<Variable> = Vec::new();
    for node in elements(list) {
        // FMI 2.0: <ScalarVariable name=.. valueReference=..><Real unit=.. start=../></ScalarVariable>;
        // FMI 3.0: <Float64 name=.. valueReference=.. unit=.. start=../>.
        let (typed, kind) = match version {
            FmiVersion::V2 => {
                if node.tag_name().name() != "ScalarVariable" {
                    continue;
                }
                let Some(typed) = elements(node).next() else {
                    return Err(r.error(
                        node,
                        format!(
                            "<ScalarVariable name=\"{}\"> has no type element (<Real>, <Integer>, <Boolean>, ...)",
                            node.attribute("name").unwrap_or("?")
                        ),
                        None,
                    ));
                };
                (typed, var_type(typed.tag_name().name()))
            }
            FmiVersion::V3 => (node, var_type(node.tag_name().name())),
        };
        let name = r.required(node, "name")?.to_string();
        let vr_text = r.required(node, "valueReference")?;
        let Ok(value_reference) = vr_text.trim().parse::<u32>() else {
            return Err(r.error(
                node,
                format!("variable {name}: valueReference=\"{vr_text}\" is not an unsigned 32-bit integer"),
                None,
            ));
        };
        let causality = match node.attribute("causality") {
            None => Causality::Local,
            Some(c) => Causality::parse(c).ok_or_else(|| {
                r.error(
                    node,
                    format!("variable {name}: causality=\"{c}\" is not one of FMI's causalities"),
                    None,
                )
            })?,
        };
        let variability = match node.attribute("variability") {
            // FMI 3.0 makes non-float variables discrete by default, FMI 2.0 every variable continuous.
            None if version == FmiVersion::V3
                && !matches!(kind, VarType::Float64 | VarType::Other("Float32")) =>
            {
                Variability::Discrete
            }
            None => Variability::Continuous,
            Some(v) => Variability::parse(v).ok_or_else(|| {
                r.error(
                    node,
                    format!("variable {name}: variability=\"{v}\" is not one of FMI's variabilities"),
                    None,
                )
            })?,
        };
        let unit = typed.attribute("unit").map(str::to_string).or_else(|| {
            let declared = typed.attribute("declaredType")?;
            units.iter().find(|(n, _)| n == declared).map(|(_, u)| u.clone())
        });
        if let Some(twin) = out.iter().find(|v| v.name == name) {
            return Err(r.error(
                node,
                format!("variable {name} is declared twice (first on line {})", twin.line),
                None,
            ));
        }
        let p = r.doc.text_pos_at(node.range().start);
        out.push(Variable {
            name,
            value_reference,
            causality,
            variability,
            kind,
            unit,
            start: typed.attribute("start").map(str::to_string),
            is_array: version == FmiVersion::V3 && child(node, "Dimension").is_some(),
            line: p.row,
            column: p.col,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const BOUNCING_BALL_3: &str = include_str!("../../../tests/fmus/reference/BouncingBall/FMI3.xml");
    const BOUNCING_BALL_2: &str = include_str!("../../../tests/fmus/reference/BouncingBall/FMI2.xml");

    #[test]
    fn both_versions_of_the_bouncing_ball_read_alike() {
        let three = parse(BOUNCING_BALL_3, "bb3").expect("FMI 3.0");
        let two = parse(BOUNCING_BALL_2, "bb2").expect("FMI 2.0");
        assert_eq!((three.version, two.version), (FmiVersion::V3, FmiVersion::V2));
        for d in [&three, &two] {
            assert_eq!(d.model_name, "BouncingBall");
            assert_eq!(d.token, "{1AE5E10D-9521-4DE3-80B9-D0EAAA7D5AF1}");
            let cs = d.co_simulation.as_ref().expect("co-simulation");
            assert_eq!(cs.model_identifier, "BouncingBall");
            assert!(cs.can_handle_variable_step);
            assert!(d.model_exchange);
            assert_eq!(d.default_experiment.stop_time, Some(3.0));
            assert_eq!(d.default_experiment.step_size, Some(1e-2));
            let h = d.variable("h").expect("h");
            assert_eq!(
                (h.value_reference, h.causality, h.kind),
                (1, Causality::Output, VarType::Float64)
            );
            assert_eq!(h.unit.as_deref(), Some("m"), "from its declared type");
            assert_eq!(h.start.as_deref(), Some("1"));
            let g = d.variable("g").expect("g");
            assert_eq!(
                (g.causality, g.variability),
                (Causality::Parameter, Variability::Fixed)
            );
            assert_eq!(d.variable("v_min").expect("v_min").causality, Causality::Local);
        }
        assert_eq!(
            three.co_simulation.as_ref().unwrap().fixed_internal_step,
            Some(1e-3)
        );
        assert_eq!(three.variable("e").unwrap().unit, None);
    }

    #[test]
    fn errors_say_where_and_what() {
        let cases = [
            (
                "<fmiModelDescription fmiVersion=\"1.0\" modelName=\"m\" guid=\"g\"/>",
                "FMI 2.0 and 3.0 only",
                1,
            ),
            (
                "<fmiModelDescription fmiVersion=\"3.0\" modelName=\"m\"/>",
                "no `instantiationToken`",
                1,
            ),
            ("<model/>", "not <fmiModelDescription>", 1),
            (
                "<fmiModelDescription fmiVersion=\"2.0\">\n<a></b>",
                "not well-formed",
                2,
            ),
            (
                "<fmiModelDescription fmiVersion=\"3.0\" modelName=\"m\" instantiationToken=\"t\">\n<ModelVariables>\n<Float64 name=\"x\" valueReference=\"-1\"/>\n</ModelVariables></fmiModelDescription>",
                "valueReference=\"-1\"",
                3,
            ),
            (
                "<fmiModelDescription fmiVersion=\"3.0\" modelName=\"m\" instantiationToken=\"t\">\n<DefaultExperiment\n stepSize=\"fast\"/></fmiModelDescription>",
                "stepSize=\"fast\" is not a finite number",
                3,
            ),
            (
                "<fmiModelDescription fmiVersion=\"3.0\" modelName=\"m\" instantiationToken=\"t\"><ModelVariables>\n<Float64 name=\"x\" valueReference=\"1\"/>\n<Float64 name=\"x\" valueReference=\"2\"/></ModelVariables></fmiModelDescription>",
                "declared twice (first on line 2)",
                3,
            ),
        ];
        for (text, want, line) in cases {
            let e = parse(text, "car.fmu!modelDescription.xml").expect_err(want);
            let shown = e.to_string();
            assert!(shown.contains(want), "{shown}");
            assert!(
                shown.starts_with(&format!("car.fmu!modelDescription.xml:{line}:")),
                "{shown}"
            );
        }
    }

    #[test]
    fn defaults_follow_each_version() {
        let three = "<fmiModelDescription fmiVersion=\"3.0\" modelName=\"m\" instantiationToken=\"t\"><ModelVariables>\
             <Int32 name=\"n\" valueReference=\"1\"/><Float64 name=\"a\" valueReference=\"2\"><Dimension start=\"3\"/></Float64>\
             </ModelVariables></fmiModelDescription>";
        let d = parse(three, "m").unwrap();
        assert_eq!(d.variable("n").unwrap().variability, Variability::Discrete);
        assert!(d.variable("a").unwrap().is_array);
        assert_eq!(d.interfaces(), "no interface");
        let two = "<fmiModelDescription fmiVersion=\"2.0\" modelName=\"m\" guid=\"t\"><ModelExchange modelIdentifier=\"m\"/><ModelVariables>\
             <ScalarVariable name=\"n\" valueReference=\"1\"><Integer/></ScalarVariable></ModelVariables></fmiModelDescription>";
        let d = parse(two, "m").unwrap();
        let n = d.variable("n").unwrap();
        assert_eq!(
            (n.variability, n.causality, n.kind),
            (Variability::Continuous, Causality::Local, VarType::Int32)
        );
        assert_eq!(d.interfaces(), "model exchange");
    }
}

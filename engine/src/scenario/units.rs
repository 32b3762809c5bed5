//! Units and values as people write them: speeds with a unit ("100 km/h"), numbers printed
//! the way they were meant (0.03, not 0.030000000000000002), TOML values as the JSON plugins
//! receive.

pub(super) const SPEED_UNITS_HELP: &str = "write a number in m/s (27.8) or a string with one of the units \
     km/h (or kph), m/s, mph, e.g. \"100 km/h\"";

pub(super) fn with_article(noun: &str) -> String {
    let article = if noun.starts_with(['a', 'e', 'i', 'o', 'u']) {
        "an"
    } else {
        "a"
    };
    format!("{article} {noun}")
}

/// Formats a number for messages: 9 significant decimals at most, so 3 * 0.01 prints as
/// 0.03 rather than 0.030000000000000002.
pub(super) fn num(x: f64) -> String {
    if !x.is_finite() {
        return format!("{x}");
    }
    let s = format!("{x:.9}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".to_owned() } else { s.to_owned() }
}

/// Converts "100 km/h", "27.8m/s", "60 MPH" to m/s. The error text names what was wrong.
pub(super) fn parse_speed(s: &str) -> Result<f64, String> {
    let t = s.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || matches!(c, '.' | '+' | '-' | 'e' | 'E')))
        .unwrap_or(t.len());
    let (number, unit) = t.split_at(split);
    let unit: String = unit.chars().filter(|c| !c.is_whitespace()).collect();
    let Ok(value) = number.parse::<f64>() else {
        return Err(format!(
            "cannot read {s:?} as a speed: it must start with a number"
        ));
    };
    let factor = match unit.to_ascii_lowercase().as_str() {
        "m/s" => 1.0,
        "km/h" | "kph" => 1.0 / 3.6,
        "mph" => 0.44704,
        "" => {
            return Err(format!(
                "speed {s:?} has no unit (a quoted speed needs one; a bare number is m/s)"
            ));
        }
        _ => return Err(format!("unknown speed unit {unit:?} in {s:?}")),
    };
    Ok(value * factor)
}

/// The TOML value as JSON. Datetimes become their TOML text; non-finite floats have no JSON
/// form and are refused rather than turned into null behind the plugin's back.
pub(super) fn toml_to_json(v: &toml::Value, path: &str) -> Result<serde_json::Value, String> {
    use serde_json::Value as J;
    Ok(match v {
        toml::Value::String(s) => J::String(s.clone()),
        toml::Value::Integer(i) => J::from(*i),
        toml::Value::Float(f) => match serde_json::Number::from_f64(*f) {
            Some(n) => J::Number(n),
            None => return Err(format!("`{path}` is {f}, which JSON cannot represent")),
        },
        toml::Value::Boolean(b) => J::Bool(*b),
        toml::Value::Datetime(d) => J::String(d.to_string()),
        toml::Value::Array(a) => J::Array(
            a.iter()
                .enumerate()
                .map(|(i, x)| toml_to_json(x, &format!("{path}[{i}]")))
                .collect::<Result<_, _>>()?,
        ),
        toml::Value::Table(t) => J::Object(
            t.iter()
                .map(|(k, x)| Ok((k.clone(), toml_to_json(x, &format!("{path}.{k}"))?)))
                .collect::<Result<_, String>>()?,
        ),
    })
}

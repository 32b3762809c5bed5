//! Overrides: how a sweep turns a case's scenario into the scenario of one run. A key addresses
//! the scenario's TOML document, not the resolved `Scenario`, so any scenario key can be varied
//! without this module knowing it: `vehicle.<id>.<field>` and `prop.<id>.<field>` pick the
//! `[[vehicle]]`/`[[prop]]` entry with that id; any other dotted key is a path of tables,
//! created as needed. The document is written back and parsed by `Scenario::from_str`, so the
//! scenario's own validation applies and a run's log attaches exactly the text that ran.

use std::path::Path;

use toml::Value;

use laneplay::scenario::Scenario;

/// One override to apply: a key's path and the value.
#[derive(Debug, Clone)]
pub(crate) struct Override<'a> {
    pub path: &'a [String],
    pub value: Value,
}

/// An override that could not be applied or that left the scenario invalid: which one (index
/// into the list given) and why.
#[derive(Debug)]
pub(crate) struct OverrideError {
    pub index: usize,
    pub message: String,
}

/// The document `base` with `overrides` applied, and the scenario it validates to. When the
/// whole set fails, the overrides are applied again one at a time to name the first one after
/// which the scenario no longer validates.
pub(crate) fn realize(
    base: &toml::Table,
    path: &Path,
    overrides: &[Override],
) -> Result<(toml::Table, Scenario), OverrideError> {
    let mut doc = base.clone();
    for (index, o) in overrides.iter().enumerate() {
        apply(&mut doc, o.path, o.value.clone()).map_err(|message| OverrideError { index, message })?;
    }
    match parse_doc(&doc, path) {
        Ok(s) => return Ok((doc, s)),
        Err(message) if overrides.is_empty() => return Err(OverrideError { index: 0, message }),
        Err(_) => {}
    }
    let mut doc = base.clone();
    for (index, o) in overrides.iter().enumerate() {
        // Applied above without error, so this cannot fail now.
        let _ = apply(&mut doc, o.path, o.value.clone());
        if let Err(message) = parse_doc(&doc, path) {
            return Err(OverrideError { index, message });
        }
    }
    // The last prefix is the whole set, which failed above; kept for a scenario check that
    // would not be a pure function of its text.
    Err(OverrideError {
        index: overrides.len() - 1,
        message: "the scenario does not validate with these overrides together".into(),
    })
}

/// Serialize and validate. The scenario error's position is in the generated text, which the
/// user never sees, so only its message and help are kept.
fn parse_doc(doc: &toml::Table, path: &Path) -> Result<Scenario, String> {
    let text = toml::to_string(doc).map_err(|e| format!("cannot write the scenario back as TOML: {e}"))?;
    Scenario::from_str(&text, Some(path)).map_err(|e| match &e.help {
        Some(h) => format!("{}\n  help: {h}", e.message),
        None => e.message.clone(),
    })
}

/// The segments of a dotted key, read with TOML's own key syntax (so `vehicle."a.b".x` works).
pub(crate) fn key_path(key: &str) -> Result<Vec<String>, String> {
    let bad = || {
        format!(
            "`{key}` is not a dotted key such as vehicle.v1.x or traffic.density (quote parts that contain dots: vehicle.\"a.b\".x)"
        )
    };
    if key.trim().is_empty() || key.contains(['\n', '\r', '=', '#']) {
        return Err(bad());
    }
    let table: toml::Table = toml::from_str(&format!("{key} = 0")).map_err(|_| bad())?;
    let mut path = Vec::new();
    let mut t = &table;
    loop {
        let mut entries = t.iter();
        let (Some((k, v)), None) = (entries.next(), entries.next()) else {
            return Err(bad());
        };
        path.push(k.clone());
        match v {
            Value::Table(inner) => t = inner,
            Value::Integer(0) => return Ok(path),
            _ => return Err(bad()),
        }
    }
}

/// Set `path` to `value` in a scenario document.
pub(crate) fn apply(doc: &mut toml::Table, path: &[String], value: Value) -> Result<(), String> {
    let Some((head, rest)) = path.split_first() else {
        return Err("empty key".into());
    };
    if head == "vehicle" || head == "prop" {
        let [id, field @ ..] = rest else {
            return Err(format!(
                "name an entry and a field: {head}.<id>.<field>, e.g. {head}.v1.x"
            ));
        };
        if field.is_empty() {
            return Err(format!(
                "name a field of {head} `{id}`: {head}.{id}.<field>, e.g. {head}.{id}.x"
            ));
        }
        let entries = doc.get_mut(head.as_str()).and_then(Value::as_array_mut);
        let ids: Vec<String> = entries
            .as_ref()
            .map(|a| {
                a.iter()
                    .filter_map(|e| e.get("id").and_then(Value::as_str).map(str::to_owned))
                    .collect()
            })
            .unwrap_or_default();
        let entry = entries.and_then(|a| {
            a.iter_mut()
                .find(|e| e.get("id").and_then(Value::as_str) == Some(id.as_str()))
                .and_then(Value::as_table_mut)
        });
        let Some(entry) = entry else {
            let known = if ids.is_empty() {
                format!("it has no [[{head}]] entries")
            } else {
                format!("its {head} ids: {}", ids.join(", "))
            };
            return Err(format!("the scenario has no [[{head}]] with id `{id}` ({known})"));
        };
        set_path(entry, field, value, &format!("{head}.{id}"))
    } else {
        set_path(doc, path, value, "")
    }
}

fn set_path(table: &mut toml::Table, path: &[String], value: Value, prefix: &str) -> Result<(), String> {
    let Some((last, parents)) = path.split_last() else {
        return Err("empty key".into());
    };
    let mut walked = prefix.to_owned();
    let mut t = table;
    for p in parents {
        if !walked.is_empty() {
            walked.push('.');
        }
        walked.push_str(p);
        let entry = t
            .entry(p.clone())
            .or_insert_with(|| Value::Table(toml::Table::new()));
        t = match entry {
            Value::Table(inner) => inner,
            other => {
                return Err(format!(
                    "`{walked}` is {} in the scenario, not a table, so it has no keys to set",
                    with_article(other.type_str())
                ));
            }
        };
    }
    t.insert(last.clone(), value);
    Ok(())
}

fn with_article(noun: &str) -> String {
    let article = if noun.starts_with(['a', 'e', 'i', 'o', 'u']) {
        "an"
    } else {
        "a"
    };
    format!("{article} {noun}")
}

// ---------------------------------------------------------------------------------------------
// The file
// ---------------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_use_toml_dotted_syntax() {
        assert_eq!(key_path("vehicle.v1.x").unwrap(), ["vehicle", "v1", "x"]);
        assert_eq!(key_path("vehicle.\"a.b\".x").unwrap(), ["vehicle", "a.b", "x"]);
        assert_eq!(key_path("duration").unwrap(), ["duration"]);
        for bad in ["", "a = 1\nb", "a..b", "a.", "x = 0"] {
            assert!(key_path(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn overrides_set_entries_and_make_tables() {
        let mut doc: toml::Table = toml::from_str(
            "[road]\nlanes = 3\n[[vehicle]]\nid = \"v1\"\nx = 1.0\n[[vehicle]]\nid = \"v2\"\nx = 2.0\n",
        )
        .unwrap();
        let path = |k: &str| key_path(k).unwrap();
        apply(&mut doc, &path("vehicle.v2.x"), Value::Float(5.0)).unwrap();
        apply(&mut doc, &path("vehicle.v1.config.T"), Value::Float(1.5)).unwrap();
        apply(&mut doc, &path("traffic.density"), Value::Integer(6)).unwrap();
        assert_eq!(doc["vehicle"][1]["x"].as_float(), Some(5.0));
        assert_eq!(doc["vehicle"][0]["x"].as_float(), Some(1.0));
        assert_eq!(doc["vehicle"][0]["config"]["T"].as_float(), Some(1.5));
        assert_eq!(doc["traffic"]["density"].as_integer(), Some(6));
        let e = apply(&mut doc, &path("vehicle.v9.x"), Value::Float(0.0)).unwrap_err();
        assert!(
            e.contains("no [[vehicle]] with id `v9` (its vehicle ids: v1, v2)"),
            "{e}"
        );
        let e = apply(&mut doc, &path("prop.p1.x"), Value::Float(0.0)).unwrap_err();
        assert!(e.contains("it has no [[prop]] entries"), "{e}");
        let e = apply(&mut doc, &path("road.lanes.x"), Value::Float(0.0)).unwrap_err();
        assert!(e.contains("`road.lanes` is an integer"), "{e}");
        assert!(apply(&mut doc, &path("vehicle.v1"), Value::Float(0.0)).is_err());
    }
}

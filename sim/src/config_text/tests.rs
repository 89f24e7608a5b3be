use super::*;
use crate::registry::{self, BuildError, BuildOptions};

/// The dotted paths of every table of `t` (itself first, as `[]`), each
/// element of an array of tables as its array's path.
fn tables(t: &toml::Table, path: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    out.push(path.clone());
    for (k, v) in t {
        let mut sub = |t: &toml::Table| {
            path.push(k.clone());
            tables(t, path, out);
            path.pop();
        };
        match v {
            toml::Value::Table(t) => sub(t),
            toml::Value::Array(items) => {
                for item in items {
                    if let toml::Value::Table(t) = item {
                        sub(t);
                    }
                }
            }
            _ => {}
        }
    }
}

fn table_at<'a>(t: &'a mut toml::Table, path: &[String]) -> &'a mut toml::Table {
    path.iter().fold(t, |t, k| match t.get_mut(k) {
        Some(toml::Value::Table(sub)) => sub,
        other => panic!("no table at {k}: {other:?}"),
    })
}

/// `key` misspelt: one letter dropped (not the first), or for a key too
/// short for that its last letter doubled; never another key of `keys`.
fn misspelt(key: &str, keys: &[String]) -> String {
    let chars: Vec<char> = key.chars().collect();
    let dropped = (1..chars.len()).rev().map(|i| {
        let mut c = chars.clone();
        c.remove(i);
        c.into_iter().collect::<String>()
    });
    let doubled = format!("{key}{}", chars[chars.len() - 1]);
    dropped
        .filter(|k| k.len() >= 2)
        .chain([doubled])
        .find(|k| !keys.contains(k))
        .expect("a misspelling that is no key")
}

fn build(entry: &registry::Entry, text: String) -> Result<(), BuildError> {
    entry
        .build(&BuildOptions {
            config_toml: Some(text),
            config_file: Some("cfg.toml".into()),
            ..BuildOptions::default()
        })
        .map(drop)
}

/// Every table of every registered controller's configuration (as `apm
/// config` prints it) refuses an unknown key, and for each of its keys,
/// misspelt and added next to it, the error names the file, the line of
/// the misspelt key, the key, the table, and suggests the key.
#[test]
fn every_table_of_every_configuration_refuses_a_misspelt_key_and_suggests_it() {
    let mut total = 0;
    let mut accepting = Vec::new();
    let mut keys_checked = 0;
    let mut tied = 0;
    for entry in registry::all() {
        let text = entry.default_config_toml().unwrap();
        let doc: toml::Table = toml::from_str(&text).unwrap();
        let mut paths = Vec::new();
        tables(&doc, &mut Vec::new(), &mut paths);
        total += paths.len();
        for path in &paths {
            let keys: Vec<String> = {
                let mut d = doc.clone();
                table_at(&mut d, path).keys().cloned().collect()
            };
            // Any unknown key: the table must refuse it.
            let mut d = doc.clone();
            table_at(&mut d, path).insert("no_such_key".into(), toml::Value::Boolean(true));
            if build(entry, toml::to_string(&d).unwrap()).is_ok() {
                accepting.push(format!("{}: [{}]", entry.name, path.join(".")));
                continue;
            }
            for key in &keys {
                let bad = misspelt(key, &keys);
                let mut d = doc.clone();
                let t = table_at(&mut d, path);
                let value = t[key].clone();
                t.insert(bad.clone(), value);
                let text = toml::to_string(&d).unwrap();
                let e = match build(entry, text.clone()) {
                    Err(BuildError::Config(e)) => e,
                    Err(other) => panic!("{}: {bad} in {path:?}: {other}", entry.name),
                    Ok(()) => panic!("{}: {bad} in {path:?} accepted", entry.name),
                };
                let at = format!("{}: `{bad}` in {path:?}: {e}", entry.name);
                assert_eq!(e.key.as_deref(), Some(bad.as_str()), "{at}");
                assert_eq!(&e.table, path, "{at}");
                let Problem::UnknownField { suggestions, .. } = &e.problem else {
                    panic!("{at}");
                };
                assert!(suggestions.contains(key), "{at}");
                tied += usize::from(suggestions.len() > 1);
                let message = e.to_string();
                assert!(message.starts_with("cfg.toml:"), "{at}");
                assert!(message.contains(&format!("unknown field `{bad}`")), "{at}");
                let place = match path.as_slice() {
                    [] => " at the top level".to_string(),
                    p => format!(" in [{}]", p.join(".")),
                };
                assert!(message.contains(&place), "{at}");
                assert!(message.contains("did you mean"), "{at}");
                assert!(message.contains(&format!("`{key}`")), "{at}");
                assert!(!message.contains('\n'), "{at}");
                // The line is the misspelt key's (its header for a table).
                let line = e.line.expect("a line");
                let shown = text.lines().nth(line - 1).unwrap_or("");
                let header = path.iter().chain([&bad]).cloned().collect::<Vec<_>>();
                assert!(
                    shown.starts_with(&format!("{bad} = "))
                        || shown == format!("[{}]", header.join(".")),
                    "{at}: line {line} is {shown:?}"
                );
                assert!(message.starts_with(&format!("cfg.toml:{line}: ")), "{at}");
                keys_checked += 1;
            }
        }
    }
    println!(
        "{} of {total} tables accept an unknown key; {keys_checked} misspelt keys refused \
         ({tied} with a tied suggestion)",
        accepting.len()
    );
    assert!(accepting.is_empty(), "{}", accepting.join("\n"));
    // 15 tables in each of the 7 paper configurations, 20 in each of the 3
    // QP ones, 8 + 9 + 9 in the baselines'. Before every table refused
    // unknown keys, 130 of them took one silently.
    assert_eq!(total, 191, "tables of every registered configuration");
}

/// `fields` as serde's list of a table's keys.
fn names(fields: &[&str]) -> Vec<String> {
    fields.iter().map(|s| s.to_string()).collect()
}

#[test]
fn the_nearest_key_is_by_edit_distance_or_a_unit_suffix() {
    let thrust = names(&["min_thrust_n", "max_thrust_n", "max_tilt_rad"]);
    assert_eq!(nearest("max_tilt_deg", &thrust), ["max_tilt_rad"]);
    assert_eq!(nearest("max_tilt", &thrust), ["max_tilt_rad"]);
    assert_eq!(nearest("max_thrust", &thrust), ["max_thrust_n"]);
    assert_eq!(nearest("mxa_tilt_rad", &thrust), ["max_tilt_rad"]);
    assert!(nearest("gravity", &thrust).is_empty());
    let pd = names(&["kp", "kd", "max_approach_speed_mps"]);
    assert_eq!(nearest("k_p", &pd), ["kp"]);
    assert_eq!(nearest("k", &pd), ["kp", "kd"]);
    assert!(nearest("x", &pd).is_empty());
    assert!(nearest("anything", &[]).is_empty());
}

fn paper_text() -> String {
    registry::find("paper-compliant")
        .unwrap()
        .default_config_toml()
        .unwrap()
}

fn paper(text: &str, file: Option<&str>) -> Box<ConfigError> {
    parse::<apm_core::paper::PaperConfig<f64>>(
        text,
        file,
        &apm_core::paper::PaperConfig::compliant(),
    )
    .unwrap_err()
}

/// The line of `text` that starts with `start`, 1-based.
fn line_of(text: &str, start: &str) -> usize {
    text.lines().position(|l| l.starts_with(start)).unwrap() + 1
}

#[test]
fn a_misspelt_key_is_named_with_its_table_line_file_and_nearest_key() {
    let text = paper_text().replace("[thrust]\n", "[thrust]\nmax_tilt_deg = 10.0\n");
    let e = paper(&text, Some("vehicle.toml"));
    let line = line_of(&text, "max_tilt_deg");
    assert_eq!(
        e.to_string(),
        format!(
            "vehicle.toml:{line}: unknown field `max_tilt_deg` in [thrust]; \
             did you mean `max_tilt_rad`?"
        )
    );
    assert_eq!(e.field().as_deref(), Some("thrust.max_tilt_deg"));
    assert_eq!(e.suggestion(), Some("max_tilt_rad"));
    // Without a file: no line (a Python dict has none), the same words.
    assert_eq!(
        paper(&text, None).to_string(),
        "configuration: unknown field `max_tilt_deg` in [thrust]; did you mean `max_tilt_rad`?"
    );
    // Deeper, and at the top level; no near key: the table's keys.
    let deep = paper_text().replace(
        "[manipulator.geometry]\n",
        "[manipulator.geometry]\nbigl = 0.2\n",
    );
    assert!(paper(&deep, None)
        .to_string()
        .ends_with("unknown field `bigl` in [manipulator.geometry]; did you mean `big_l`?"));
    let top = format!("thrust_gain = 2.0\n{}", paper_text());
    let e = paper(&top, Some("f.toml"));
    assert_eq!(e.field().as_deref(), Some("thrust_gain"));
    assert!(e.to_string().starts_with(
        "f.toml:1: unknown field `thrust_gain` at the top level; did you mean `thrust`?"
    ));
    let far = paper_text().replace("[thrust]\n", "[thrust]\nzzz = 1\n");
    assert!(paper(&far, None).to_string().ends_with(
        "unknown field `zzz` in [thrust]; expected `min_thrust_n`, `max_thrust_n` or `max_tilt_rad`"
    ));
}

#[test]
fn the_other_errors_are_one_line_naming_the_key() {
    // Missing key.
    let text = paper_text().replace("gravity_mps2 = 9.81\n", "");
    let e = paper(&text, None);
    assert_eq!(e.problem, Problem::MissingField);
    assert_eq!(e.field().as_deref(), Some("gravity_mps2"));
    assert_eq!(
        e.to_string(),
        "configuration: missing field `gravity_mps2` at the top level"
    );
    assert_eq!(
        paper(&text, Some("c.toml")).to_string(),
        "c.toml: missing field `gravity_mps2` at the top level"
    );
    let text = paper_text().replace("max_tilt_rad = 0.6\n", "");
    let e = paper(&text, Some("c.toml"));
    assert_eq!(e.field().as_deref(), Some("thrust.max_tilt_rad"));
    assert!(
        e.to_string()
            .ends_with(": missing field `max_tilt_rad` in [thrust]"),
        "{e}"
    );
    // Wrong type inside an array.
    let text = paper_text().replace("stiffness = [25.0,", "stiffness = [\"stiff\",");
    let e = paper(&text, Some("c.toml"));
    assert_eq!(
        e.field().as_deref(),
        Some("translational_admittance.params.stiffness")
    );
    assert_eq!(e.index, "[0]");
    let m = e.to_string();
    assert!(
        m.starts_with(&format!(
            "c.toml:{}: invalid type",
            line_of(&text, "stiffness = [\"stiff\"")
        )),
        "{m}"
    );
    assert!(
        m.ends_with("at `translational_admittance.params.stiffness[0]`"),
        "{m}"
    );
    // A syntax error: the line's key and table.
    let text = paper_text().replace("max_tilt_rad = 0.6", "max_tilt_rad = 0.6 0.7");
    let e = paper(&text, Some("c.toml"));
    assert_eq!(e.field().as_deref(), Some("thrust.max_tilt_rad"), "{e}");
    assert!(e
        .to_string()
        .starts_with(&format!("c.toml:{}: ", line_of(&text, "max_tilt_rad"))));
    assert!(!e.to_string().contains('\n'), "{e}");
}

#[test]
fn an_unknown_solver_kind_suggests_the_nearest() {
    let entry = registry::find("qp-clarabel").unwrap();
    let text = entry
        .default_config_toml()
        .unwrap()
        .replace("kind = \"clarabel\"", "kind = \"clarabl\"");
    let Err(BuildError::Config(e)) = build(entry, text) else {
        panic!("accepted");
    };
    assert_eq!(e.field().as_deref(), Some("solver.kind"), "{e}");
    assert_eq!(e.suggestion(), Some("clarabel"), "{e}");
    assert!(e
        .to_string()
        .contains("unknown value `clarabl` of `kind` in [solver]; did you mean `clarabel`?"));
}

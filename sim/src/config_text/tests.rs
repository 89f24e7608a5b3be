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
                // The column is the misspelt name's, in its line or header.
                let column = shown.rfind(bad.as_str()).unwrap() + 1;
                assert_eq!(e.column, Some(column), "{at}");
                assert!(
                    message.starts_with(&format!("cfg.toml:{line}:{column}: ")),
                    "{at}"
                );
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
            "vehicle.toml:{line}:1: unknown field `max_tilt_deg` in [thrust]; \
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
        "f.toml:1:1: unknown field `thrust_gain` at the top level; did you mean `thrust`?"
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
    // The column is the offending element's, not the key's.
    let line = line_of(&text, "stiffness = [\"stiff\"");
    let column = text
        .lines()
        .nth(line - 1)
        .unwrap()
        .find("\"stiff\"")
        .unwrap()
        + 1;
    assert_eq!((e.line, e.column), (Some(line), Some(column)), "{m}");
    assert!(
        m.starts_with(&format!("c.toml:{line}:{column}: invalid type")),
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
    // The column is the value's (toml 1 reads `0.6 0.7` as one bare
    // word, an unquoted string).
    let line = line_of(&text, "max_tilt_rad");
    let column = text.lines().nth(line - 1).unwrap().find("0.6 0.7").unwrap() + 1;
    assert!(
        e.to_string()
            .starts_with(&format!("c.toml:{line}:{column}: ")),
        "{e}"
    );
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

fn built(entry: &str, options: BuildOptions) -> Result<toml::Table, BuildError> {
    let b = registry::find(entry).unwrap().build(&options)?;
    Ok(toml::from_str(&b.config_toml).unwrap())
}

fn default_table(entry: &str, vehicle: Option<apm_core::vehicle::Vehicle>) -> toml::Table {
    built(
        entry,
        BuildOptions {
            vehicle: vehicle.map(|v| v.description()),
            ..BuildOptions::default()
        },
    )
    .unwrap()
}

fn partial(text: &str, set: &[&str]) -> BuildOptions {
    BuildOptions {
        config_toml: (!text.is_empty()).then(|| text.to_string()),
        config_file: (!text.is_empty()).then(|| "part.toml".to_string()),
        config_set: set.iter().map(|s| s.to_string()).collect(),
        ..BuildOptions::default()
    }
}

fn config_error(entry: &str, options: BuildOptions) -> Box<ConfigError> {
    match built(entry, options) {
        Err(BuildError::Config(e)) => e,
        other => panic!("not a configuration error: {other:?}"),
    }
}

fn kp(t: &toml::Table, path: &[&str]) -> toml::Value {
    let mut v = t;
    for k in path {
        v = v[*k].as_table().unwrap();
    }
    v["kp"].clone()
}

/// A partial file sets its keys over the default, and every other key is
/// the default's, bit for bit; over a vehicle, the vehicle's derived
/// config; `--set` goes after the file, in order.
#[test]
fn a_partial_configuration_sets_its_keys_over_the_preset_or_vehicle() {
    use apm_core::vehicle::Vehicle;
    for (entry, pd) in [
        ("paper-compliant", &["position_pd"][..]),
        ("qp-clarabel", &["paper", "position_pd"][..]),
    ] {
        for vehicle in [None, Some(Vehicle::Crazyflie)] {
            let mut expected = default_table(entry, vehicle);
            let table = |t: &mut toml::Table| -> toml::Table {
                let mut t = t;
                for k in pd {
                    t = t.get_mut(*k).unwrap().as_table_mut().unwrap();
                }
                t.clone()
            };
            // K_p 20 % up, given as the diagonal, written back as the matrix.
            let diag: Vec<f64> = (0..3)
                .map(|i| 1.2 * table(&mut expected)["kp"][i][i].as_float().unwrap())
                .collect();
            let header = format!(
                "[{}]\nkp = [{:?}, {:?}, {:?}]\n",
                pd.join("."),
                diag[0],
                diag[1],
                diag[2]
            );
            let mut o = partial(&header, &[]);
            o.vehicle = vehicle.map(|v| v.description());
            let got = built(entry, o).unwrap();
            {
                let mut t = &mut expected;
                for k in pd {
                    t = t.get_mut(*k).unwrap().as_table_mut().unwrap();
                }
                let z = 0.0;
                let m = [[diag[0], z, z], [z, diag[1], z], [z, z, diag[2]]];
                t.insert("kp".into(), toml::Value::try_from(m).unwrap());
            }
            assert_ne!(got, default_table(entry, vehicle));
            assert_eq!(got, expected, "{entry} {vehicle:?}");
        }
    }
    // `--set` over the file, in order; a dotted key in the file.
    let o = partial(
        "position_pd.kp = [30.0, 30.0, 40.0]\n",
        &["position_pd.kp=[31,31,41]", "thrust.max_tilt_rad=0.5"],
    );
    let got = built("paper-compliant", o).unwrap();
    assert_eq!(
        kp(&got, &["position_pd"]),
        toml::Value::try_from([[31.0, 0.0, 0.0], [0.0, 31.0, 0.0], [0.0, 0.0, 41.0]]).unwrap()
    );
    assert_eq!(got["thrust"]["max_tilt_rad"].as_float(), Some(0.5));
    // A solver setting of the same kind merges; a bare word is a string.
    let got = built(
        "qp-clarabel",
        partial("", &["solver.kind=clarabel", "solver.max_iter=7"]),
    )
    .unwrap();
    assert_eq!(got["solver"]["max_iter"].as_integer(), Some(7));
    let full = default_table("qp-clarabel", None);
    assert_eq!(
        got["solver"].as_table().unwrap().len(),
        full["solver"].as_table().unwrap().len()
    );
}

/// What a partial layer gets wrong is named as in a full file: the layer
/// (file and line, or the `--set`), the key, its table and the nearest key;
/// the merged result is validated whole.
#[test]
fn a_partial_configuration_is_refused_naming_the_layer_line_and_key() {
    // The misspelt key after a table the file sets only in part (the
    // parse of the file alone stops at a missing key first).
    let text = "[position_pd]\nkp = [1.0, 1.0, 1.0]\n\n[thrust]\nmax_tilt_deg = 0.4\n";
    let e = config_error("paper-compliant", partial(text, &[]));
    assert_eq!(
        e.to_string(),
        "part.toml:5:1: unknown field `max_tilt_deg` in [thrust]; did you mean `max_tilt_rad`?"
    );
    let e = config_error(
        "paper-compliant",
        partial("position_pd.kq = [1.0, 1.0, 1.0]\n", &[]),
    );
    assert!(
        e.to_string()
            .starts_with("part.toml:1:13: unknown field `kq` in [position_pd]; did you mean"),
        "{e}"
    );
    // A wrong type, in the file and in a `--set`.
    let e = config_error(
        "paper-compliant",
        partial("# tuned\n[thrust]\nmax_tilt_rad = \"steep\"\n", &[]),
    );
    assert_eq!(e.field().as_deref(), Some("thrust.max_tilt_rad"));
    assert!(
        e.to_string().starts_with("part.toml:3:16: invalid type"),
        "{e}"
    );
    let e = config_error(
        "paper-compliant",
        partial(
            "[thrust]\nmax_tilt_rad = 0.5\n",
            &["position_pd.kpp=[1,1,1]"],
        ),
    );
    assert_eq!(
        e.to_string(),
        "--set position_pd.kpp=[1,1,1]: unknown field `kpp` in [position_pd]; did you mean `kp`?"
    );
    // A `--set` that is no assignment.
    let e = config_error("paper-compliant", partial("", &["position_pd.kp"]));
    assert_eq!(
        e.to_string(),
        "--set position_pd.kp: expected KEY=VALUE, e.g. position_pd.kp=[30,30,40]"
    );
    let e = config_error("paper-compliant", partial("", &["position pd.kp=1"]));
    assert!(
        e.to_string().starts_with("--set position pd.kp=1: the key"),
        "{e}"
    );
    // Another solver kind replaces the table: its keys are needed.
    let e = config_error("qp-clarabel", partial("", &["solver.kind=osqp"]));
    assert_eq!(e.problem, Problem::MissingField, "{e}");
    assert_eq!(e.table, ["solver"]);
    assert!(
        e.to_string()
            .starts_with("--set solver.kind=osqp: missing field `"),
        "{e}"
    );
    // Validated whole: a minimum thrust the Crazyflie cannot give, a
    // negative gain.
    let mut o = partial("", &["thrust.min_thrust_n=1.0"]);
    o.vehicle = Some(apm_core::vehicle::Vehicle::Crazyflie.description());
    let Err(BuildError::Invalid(why)) = built("paper-compliant", o) else {
        panic!("accepted");
    };
    assert!(
        why.starts_with("thrust.min_thrust_n = 1 N is not below"),
        "{why}"
    );
    assert!(matches!(
        built("paper-compliant", partial("", &["position_pd.kp=[-1,1,1]"])),
        Err(BuildError::Invalid(_))
    ));
}

fn table(text: &str) -> toml::Table {
    toml::from_str(text).unwrap()
}

fn with_table(t: &toml::Table) -> BuildOptions {
    BuildOptions {
        config_table: Some(t.clone()),
        ..BuildOptions::default()
    }
}

/// The same partial configuration as a table (Python's dict) and as the
/// text it writes: `table_over` builds what `parse_over` does, key for key,
/// over the preset and over a vehicle; a full table is that configuration.
#[test]
fn a_table_is_laid_over_the_preset_as_its_text_is() {
    use apm_core::vehicle::Vehicle;
    let cases = [
        ("paper-compliant", "[position_pd]\nkp = [30, 30, 40]\n"),
        (
            "paper-compliant",
            "[position_pd]\nkp = [30, 30, 40]\n[thrust]\nmax_tilt_rad = 0.5\n",
        ),
        (
            "paper-soft",
            "[translational_admittance.params]\nstiffness = [7.5, 7.5, 7.5]\n",
        ),
        (
            "qp-clarabel",
            "[paper.position_pd]\nkp = [30, 30, 40]\n[solver]\nkind = \"clarabel\"\nmax_iter = 7\n",
        ),
        ("px4-cascade", "position_p = [1.0, 1.0, 1.5]\n"),
    ];
    for (entry, text) in cases {
        for vehicle in [None, Some(Vehicle::Crazyflie.description())] {
            let by_text = built(
                entry,
                BuildOptions {
                    vehicle,
                    ..partial(text, &[])
                },
            );
            let by_table = built(
                entry,
                BuildOptions {
                    vehicle,
                    ..with_table(&table(text))
                },
            );
            // Over the Crazyflie some gains are refused whole (unstable
            // at its mass): refused alike.
            assert_eq!(by_table, by_text, "{entry}: {text}");
            if vehicle.is_none() {
                assert_ne!(by_table.unwrap(), default_table(entry, None));
            }
        }
    }
    // A full configuration, changed in one key: that configuration.
    let mut full = default_table("paper-compliant", None);
    full["mass_kg"] = toml::Value::Float(3.1);
    let got = built("paper-compliant", with_table(&full)).unwrap();
    assert_eq!(got, full);
    // Directly: the same value as the text path, for the same input.
    let base = apm_core::paper::PaperConfig::<f64>::compliant();
    let text = "[position_pd]\nkd = [9, 9, 12]\n";
    let layer = Layer { text, source: None };
    assert_eq!(
        table_over(&base, &table(text)).unwrap(),
        parse_over(&base, &[layer]).unwrap()
    );
}

/// The text path's error for `text` (laid over `entry`'s default as
/// Python's text was, with no file), its line and column dropped: what the
/// typed path must say of the same keys.
fn text_error_without_line(entry: &str, text: &str) -> Box<ConfigError> {
    let mut e = config_error(
        entry,
        BuildOptions {
            config_toml: Some(text.to_string()),
            ..BuildOptions::default()
        },
    );
    assert!(e.line.is_some(), "{e}");
    e.line = None;
    e.column = None;
    e
}

/// A table's unknown key is named with its table and the nearest known
/// key, as in a text; a wrong type names the key, its index and the
/// value given; a solver kind without its keys is a missing key. Each is
/// the text path's error for the same input, without a line.
#[test]
fn a_table_is_refused_as_its_text_is_naming_the_key_and_value() {
    let cases = [
        ("paper-compliant", "[position_pd]\nkpp = [30, 30, 40]\n"),
        ("paper-compliant", "mass = 3.0\n"),
        ("paper-compliant", "[thrust]\nmax_tilt_deg = 0.4\n"),
        ("paper-compliant", "[thrust]\nmax_tilt_rad = \"steep\"\n"),
        (
            "paper-compliant",
            "[translational_admittance.params]\nstiffness = [\"stiff\", 25.0, 25.0]\n",
        ),
        ("qp-clarabel", "[solver]\nkind = \"osqp\"\n"),
        (
            "qp-clarabel",
            "[solver]\nkind = \"clarabel\"\nmax_itr = 7\n",
        ),
        ("qp-clarabel", "[solver]\nkind = \"clarabl\"\n"),
    ];
    for (entry, text) in cases {
        let typed = config_error(entry, with_table(&table(text)));
        assert_eq!(typed, text_error_without_line(entry, text), "{text}");
        assert_eq!((typed.file.as_deref(), typed.line), (None, None));
        assert!(typed.to_string().starts_with("configuration: "), "{typed}");
    }
    let e = config_error(
        "paper-compliant",
        with_table(&table("[position_pd]\nkpp = [30, 30, 40]\n")),
    );
    assert_eq!(
        e.to_string(),
        "configuration: unknown field `kpp` in [position_pd]; did you mean `kp`?"
    );
    assert_eq!(e.field().as_deref(), Some("position_pd.kpp"));
    assert_eq!(e.suggestion(), Some("kp"));
    // A wrong type: the key, and the value in the message and at the key.
    let t = table("[thrust]\nmax_tilt_rad = \"steep\"\n");
    let e = config_error("paper-compliant", with_table(&t));
    assert_eq!(e.field().as_deref(), Some("thrust.max_tilt_rad"));
    assert!(
        e.to_string()
            .starts_with("configuration: invalid type: string \"steep\", expected"),
        "{e}"
    );
    assert!(e.to_string().ends_with(" at `thrust.max_tilt_rad`"), "{e}");
    assert_eq!(
        value_at(&t, &e.field().unwrap()).and_then(|v| v.as_str()),
        Some("steep")
    );
    let t = table("[translational_admittance.params]\nstiffness = [\"stiff\", 25.0, 25.0]\n");
    let e = config_error("paper-compliant", with_table(&t));
    assert_eq!(
        (e.field().as_deref(), e.index.as_str()),
        (Some("translational_admittance.params.stiffness"), "[0]")
    );
    let at = format!("{}{}", e.field().unwrap(), e.index);
    assert_eq!(value_at(&t, &at).and_then(|v| v.as_str()), Some("stiff"));
    // Another solver kind replaces the table: its keys are needed.
    let e = config_error(
        "qp-clarabel",
        with_table(&table("[solver]\nkind = \"osqp\"\n")),
    );
    assert_eq!(
        (e.problem.clone(), e.table.clone()),
        (Problem::MissingField, vec!["solver".to_string()])
    );
    // Validated whole: each key fine, the whole refused.
    let Err(BuildError::Invalid(why)) = built(
        "paper-compliant",
        BuildOptions {
            vehicle: Some(apm_core::vehicle::Vehicle::Crazyflie.description()),
            ..with_table(&table("[thrust]\nmin_thrust_n = 1.0\n"))
        },
    ) else {
        panic!("accepted");
    };
    assert!(
        why.starts_with("thrust.min_thrust_n = 1 N is not below"),
        "{why}"
    );
}

/// A vehicle description as a table: read with no text, its misspelt key
/// suggested, its figures validated.
#[test]
fn a_vehicle_table_is_read_and_refused_without_text() {
    use apm_core::vehicle::Vehicle;
    let d = Vehicle::Px4Sih.description::<f64>();
    let t = match toml::Value::try_from(d).unwrap() {
        toml::Value::Table(t) => t,
        other => panic!("{other:?}"),
    };
    assert_eq!(
        crate::vehicle::from_table(t.clone(), "vehicle=").unwrap(),
        d
    );
    let mut bad = t.clone();
    let mass = bad.remove("mass_kg").unwrap();
    bad.insert("mass".into(), mass);
    assert_eq!(
        crate::vehicle::from_table(bad, "vehicle=")
            .unwrap_err()
            .to_string(),
        "vehicle=: unknown field `mass` at the top level; did you mean `mass_kg`?"
    );
    let mut bad = t;
    bad["mass_kg"] = toml::Value::Float(-1.0);
    let e = crate::vehicle::from_table(bad, "vehicle=")
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("vehicle=: "), "{e}");
    assert!(e.contains("mass_kg"), "{e}");
}

/// `value_at` reads dotted keys and indices.
#[test]
fn value_at_reads_dotted_keys_and_indices() {
    let t = table("a = 1\n[b]\nc = [[1, 2], [3, 4]]\n[[d]]\ne = \"x\"\n[[d]]\ne = \"y\"\n");
    assert_eq!(value_at(&t, "a").and_then(|v| v.as_integer()), Some(1));
    assert_eq!(
        value_at(&t, "b.c[1][0]").and_then(|v| v.as_integer()),
        Some(3)
    );
    assert_eq!(value_at(&t, "d[1].e").and_then(|v| v.as_str()), Some("y"));
    assert!(value_at(&t, "b.x").is_none());
    assert!(value_at(&t, "a.b").is_none());
    assert!(value_at(&t, "b.c[9]").is_none());
}

//! `--config FILE.toml`: options from a file, for every subcommand that declares a `config`
//! argument (today `live servo`), so that a robot set-up is one file.
//!
//! The file is flat, one `key = value` per option, the keys the long flags without `--`
//! (`_` and `-` alike): `max_linear = 0.05`, `robot = "udp:127.0.0.1:9000"`, `fov_guard = true`.
//! It is turned into flags before clap parses, so every value goes through the option's own
//! parser and check, exactly as on the command line. A flag given on the command line wins
//! over the file's (the file's is left out). Unknown keys, nested tables and values of the
//! wrong kind are errors naming the key.

use anyhow::{bail, Context};
use clap::CommandFactory;
use std::ffi::OsString;
use std::path::Path;

/// The argument id that marks a subcommand as reading `--config`.
const CONFIG: &str = "config";

/// `argv` with the options of its `--config FILE` inserted right after the subcommand path
/// (`vs3d live servo`); unchanged when the subcommand has no `config` argument or none is
/// given. `--config FILE` itself stays in place for clap.
pub fn expand(argv: Vec<OsString>) -> anyhow::Result<Vec<OsString>> {
    let root = super::Cli::command();
    let mut cmd = &root;
    let mut path = vec!["vs3d".to_string()];
    let mut at = 1;
    while let Some(sc) = argv
        .get(at)
        .and_then(|t| t.to_str())
        .and_then(|t| cmd.find_subcommand(t))
    {
        path.push(sc.get_name().to_string());
        cmd = sc;
        at += 1;
    }
    if !cmd.get_arguments().any(|a| a.get_id() == CONFIG) {
        return Ok(argv);
    }
    let name = path.join(" ");
    // The user's own tokens after the subcommand, up to `--`.
    let user: Vec<String> = argv[at..]
        .iter()
        .map(|t| t.to_string_lossy().into_owned())
        .take_while(|t| t != "--")
        .collect();
    let mut files = Vec::new();
    for (i, t) in user.iter().enumerate() {
        if t == "--config" {
            match user.get(i + 1) {
                Some(f) => files.push(f.clone()),
                None => return Ok(argv), // clap reports the missing value
            }
        } else if let Some(f) = t.strip_prefix("--config=") {
            files.push(f.to_string());
        }
    }
    let file = match files.as_slice() {
        [] => return Ok(argv),
        [f] => f.clone(),
        _ => bail!("--config is given {} times: give one file", files.len()),
    };
    let flags = flags_from_file(cmd, &name, Path::new(&file), &user)?;
    let mut out = argv[..at].to_vec();
    out.extend(flags.into_iter().map(OsString::from));
    out.extend(argv[at..].iter().cloned());
    Ok(out)
}

/// Whether the user's tokens set the option `a` (`--long`, `--long=V`, `-s`, `-sV`).
fn given(a: &clap::Arg, user: &[String]) -> bool {
    let longs: Vec<String> = a
        .get_long_and_visible_aliases()
        .into_iter()
        .flatten()
        .map(|l| format!("--{l}"))
        .collect();
    let short = a.get_short().map(|c| format!("-{c}"));
    user.iter().any(|t| {
        longs
            .iter()
            .any(|l| t == l || t.starts_with(&format!("{l}=")))
            || short.as_ref().is_some_and(|s| t.starts_with(s.as_str()))
    })
}

/// The flags a config file stands for, with the options the command line sets left out.
fn flags_from_file(
    cmd: &clap::Command,
    name: &str,
    file: &Path,
    user: &[String],
) -> anyhow::Result<Vec<String>> {
    let shown = file.display();
    let text = std::fs::read_to_string(file)
        .with_context(|| format!("--config {shown}: cannot read the file"))?;
    let table: toml::Table = toml::from_str(&text)
        .map_err(|e| anyhow::anyhow!("--config {shown}: not a valid TOML file: {e}"))?;
    let mut flags = Vec::new();
    for (key, value) in &table {
        let long = key.replace('_', "-");
        let arg = cmd
            .get_arguments()
            .find(|a| a.get_long() == Some(long.as_str()))
            .filter(|a| !matches!(a.get_id().as_str(), CONFIG | "help" | "version"));
        let Some(arg) = arg else {
            bail!(
                "--config {shown}: unknown key '{key}': `{name}` has no option --{long} (the keys are its long options without the leading --, see `{name} --help`)"
            );
        };
        if given(arg, user) {
            continue; // the command line wins
        }
        let takes_value = arg.get_action().takes_values();
        let bad = |what: &str| anyhow::anyhow!("--config {shown}: key '{key}' (--{long}) {what}");
        match value {
            toml::Value::Boolean(b) if !takes_value => {
                if *b {
                    flags.push(format!("--{long}"));
                }
            }
            _ if !takes_value => {
                return Err(bad(&format!(
                    "is a switch: write `{key} = true` or `{key} = false`, not a {}",
                    value.type_str()
                )))
            }
            toml::Value::Boolean(_) => return Err(bad("takes a value, not true/false")),
            toml::Value::Table(_) => {
                return Err(bad(
                    "is a table: the file is flat, one `key = value` per option",
                ))
            }
            v => flags.push(format!(
                "--{long}={}",
                scalar_or_list(v).map_err(|e| bad(&e))?
            )),
        }
    }
    Ok(flags)
}

/// A TOML value as the text of a flag's value: strings as they are, numbers as written by Rust
/// (`0.05`, `30`), an array of scalars as `X,Y,Z` (the vector flags' form).
fn scalar_or_list(v: &toml::Value) -> Result<String, String> {
    Ok(match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(f) => f.to_string(),
        toml::Value::Datetime(d) => d.to_string(),
        toml::Value::Array(items) => items
            .iter()
            .map(|x| match x {
                toml::Value::Array(_) | toml::Value::Table(_) => {
                    Err("is an array of arrays or tables: give X,Y,Z as [x, y, z]".to_string())
                }
                x => scalar_or_list(x),
            })
            .collect::<Result<Vec<_>, _>>()?
            .join(","),
        toml::Value::Boolean(b) => b.to_string(),
        toml::Value::Table(_) => return Err("is a table".into()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    #[cfg(feature = "vision")]
    use clap::Parser;

    fn argv(args: &[&str]) -> Vec<OsString> {
        args.iter().map(OsString::from).collect()
    }

    #[cfg(feature = "vision")]
    fn strings(v: Vec<OsString>) -> Vec<String> {
        v.into_iter()
            .map(|s| s.to_string_lossy().into_owned())
            .collect()
    }

    #[cfg(feature = "vision")]
    fn file(text: &str) -> tempfile::NamedTempFile {
        let f = tempfile::Builder::new().suffix(".toml").tempfile().unwrap();
        std::fs::write(f.path(), text).unwrap();
        f
    }

    const SERVO: [&str; 7] = [
        "vs3d",
        "live",
        "servo",
        "--source",
        "dataset:d",
        "--target",
        "t",
    ];

    // `live servo`'s flags: the vision build's (without it, `live` takes any arguments and says
    // what to install).
    #[cfg(feature = "vision")]
    #[test]
    fn a_file_becomes_flags_and_the_command_line_wins() {
        let f = file(
            "max_linear = 0.05\nmax-angular = 20\nrobot = \"udp:127.0.0.1:9000\"\nfov_guard = true\nview = false\nwatchdog_ms = 250\n",
        );
        let p = f.path().to_str().unwrap();
        let mut a = SERVO.to_vec();
        a.extend(["--max-linear", "0.02", "--config", p]);
        let out = strings(expand(argv(&a)).unwrap());
        // Inserted after `vs3d live servo`, sorted by key; --max-linear left to the command line.
        assert_eq!(
            out[..3 + 5],
            [
                "vs3d",
                "live",
                "servo",
                "--fov-guard",
                "--max-angular=20",
                "--robot=udp:127.0.0.1:9000",
                "--watchdog-ms=250",
                "--source",
            ]
        );
        assert!(
            !out.iter()
                .any(|t| t == "--view" || t == "--max-linear=0.05"),
            "{out:?}"
        );
        assert_eq!(
            out.iter().filter(|t| t.starts_with("--max-linear")).count(),
            1
        );
        // What it expands to parses as the command line would.
        super::super::Cli::try_parse_from(&out).unwrap();
        // `--config=FILE` is the same.
        let mut b = SERVO.to_vec();
        let eq = format!("--config={p}");
        b.push(&eq);
        let out = strings(expand(argv(&b)).unwrap());
        assert!(out.contains(&"--max-linear=0.05".to_string()), "{out:?}");
    }

    #[test]
    fn without_config_or_config_argument_argv_is_unchanged() {
        let a = argv(&SERVO);
        assert_eq!(expand(a.clone()).unwrap(), a);
        // `replay` has no config argument: left to clap, which refuses --config.
        let r = argv(&["vs3d", "replay", "d", "--out", "o", "--config", "x.toml"]);
        assert_eq!(expand(r.clone()).unwrap(), r);
    }

    // `live servo`'s flags: the vision build's (without it, `live` takes any arguments and says
    // what to install).
    #[cfg(feature = "vision")]
    #[test]
    fn bad_files_are_errors_naming_the_key() {
        for (text, needle) in [
            (
                "max_lienar = 0.05\n",
                "unknown key 'max_lienar': `vs3d live servo` has no option --max-lienar",
            ),
            ("config = \"other.toml\"\n", "unknown key 'config'"),
            ("help = true\n", "unknown key 'help'"),
            (
                "fov_guard = 1\n",
                "key 'fov_guard' (--fov-guard) is a switch: write `fov_guard = true`",
            ),
            (
                "max_linear = true\n",
                "key 'max_linear' (--max-linear) takes a value, not true/false",
            ),
            ("[robot]\nport = 1\n", "key 'robot' (--robot) is a table"),
            (
                "max_linear = [[1]]\n",
                "key 'max_linear' (--max-linear) is an array of arrays",
            ),
            ("max_linear = \n", "not a valid TOML file"),
        ] {
            let f = file(text);
            let mut a = SERVO.to_vec();
            a.extend(["--config", f.path().to_str().unwrap()]);
            let e = format!("{:#}", expand(argv(&a)).unwrap_err());
            assert!(e.contains(needle), "{text:?}: {e}");
        }
        let mut a = SERVO.to_vec();
        a.extend(["--config", "/nonexistent/robot.toml"]);
        let e = format!("{:#}", expand(argv(&a)).unwrap_err());
        assert!(
            e.contains("--config /nonexistent/robot.toml: cannot read the file"),
            "{e}"
        );
        let f = file("");
        let p = f.path().to_str().unwrap();
        let mut a = SERVO.to_vec();
        a.extend(["--config", p, "--config", p]);
        let e = format!("{:#}", expand(argv(&a)).unwrap_err());
        assert!(e.contains("--config is given 2 times"), "{e}");
    }

    /// A value the option's own parser refuses is refused as on the command line.
    // `live servo`'s flags: the vision build's (without it, `live` takes any arguments and says
    // what to install).
    #[cfg(feature = "vision")]
    #[test]
    fn values_go_through_the_options_own_checks() {
        let f = file("max_linear = -1.0\n");
        let mut a = SERVO.to_vec();
        a.extend(["--config", f.path().to_str().unwrap()]);
        let out = expand(argv(&a)).unwrap();
        let e = super::super::Cli::try_parse_from(out)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--max-linear"), "{e}");
    }
}

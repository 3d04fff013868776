//! `wire-mirrors`: write `python/frsba/wire.py` (and docs/python.md's type table) from the Rust
//! wire types; `--check` fails naming each type and field where the committed files differ;
//! `--layout-json` prints the compiled layout for the Python layout test.

use std::process::ExitCode;

const USAGE: &str = "usage: wire-mirrors [--check [--wire-py FILE] | --layout-json]";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut other_file = None;
    let mode = match args.as_slice() {
        [] => "write",
        [a] if a == "--check" => "check",
        [a, b, file] if a == "--check" && b == "--wire-py" => {
            other_file = Some(std::path::PathBuf::from(file));
            "check"
        }
        [a] if a == "--layout-json" => "json",
        [a] if a == "--help" || a == "-h" => {
            println!("{USAGE}");
            return ExitCode::SUCCESS;
        }
        other => {
            eprintln!("wire-mirrors: unknown arguments {other:?}\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    let root = frsba_wire_mirrors::repo_root();
    let result = frsba_wire_mirrors::generate().and_then(|g| match mode {
        "check" => match &other_file {
            // Another copy of wire.py (a test's altered one): that file alone.
            Some(file) => frsba_wire_mirrors::check_file(file, &g).map(|()| {
                println!("wire-mirrors: {} matches the Rust wire types", file.display());
            }),
            None => frsba_wire_mirrors::check_all(&root, &g).map(|()| {
                println!("wire-mirrors: python/frsba/wire.py and docs/python.md match the Rust wire types");
            }),
        },
        "json" => {
            println!("{:#}", frsba_wire_mirrors::layout_json(&g));
            Ok(())
        }
        _ => frsba_wire_mirrors::write_all(&root, &g).map(|paths| {
            for p in paths {
                println!("wire-mirrors: wrote {}", p.display());
            }
        }),
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("wire-mirrors: {e}");
            ExitCode::FAILURE
        }
    }
}

//! The Python mirrors of frsba's wire types, generated from one source: the compiled Rust types
//! for the layout ([`layout`]: sizes, alignments, offsets, iceoryx2 type names) and the Rust
//! source for what the compiler does not keep ([`source`]: field docs, enums, constants, topic
//! names). [`render`] writes `python/frsba/wire.py` and the type table of docs/python.md;
//! [`check`] compares the committed files with them, naming each type and field that drifted.

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod check;
pub mod layout;
pub mod render;
pub mod source;

use std::path::{Path, PathBuf};

/// What the Rust side gives.
#[derive(Debug, Clone)]
pub struct Generated {
    pub wire_py: String,
    pub docs_table: String,
    pub types: Vec<layout::TypeLayout>,
}

/// Why the mirrors could not be generated or checked.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Source(#[from] source::SourceError),
    #[error(transparent)]
    Render(#[from] render::RenderError),
    #[error("constant {name}: {source_value} in {path}, {compiled} compiled")]
    Constant {
        name: &'static str,
        path: &'static str,
        source_value: String,
        compiled: String,
    },
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: cannot write: {source}", path.display())]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: no generated table between `{}` and `{}`", path.display(), render::DOCS_BEGIN, render::DOCS_END)]
    NoDocsMarkers { path: PathBuf },
    #[error(
        "{} differs from the Rust types:\n{}\nregenerate it: cargo run --release -p frsba-wire-mirrors",
        path.display(),
        drifts.iter().map(|d| format!("  {d}")).collect::<Vec<_>>().join("\n")
    )]
    Drift {
        path: PathBuf,
        drifts: Vec<check::Drift>,
    },
}

/// The repository root (the generator is compiled from it).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The constants the source parse reads that the compiled crate also exports: equal, or the
/// parse is wrong.
fn check_constants(src: &source::Source) -> Result<(), Error> {
    let compiled: [(&'static str, &'static str, i128); 6] = [
        (
            "shared/wire/src/bus.rs",
            "SUBSCRIBER_BUFFER",
            frsba_wire::bus::SUBSCRIBER_BUFFER as i128,
        ),
        (
            "shared/wire/src/bus.rs",
            "HISTORY",
            frsba_wire::bus::HISTORY as i128,
        ),
        (
            "shared/wire/src/bus.rs",
            "SINK_HEADROOM",
            frsba_wire::bus::SINK_HEADROOM as i128,
        ),
        (
            "shared/wire/src/types.rs",
            "MAX_EDGES",
            frsba_wire::MAX_EDGES as i128,
        ),
        (
            "shared/wire/src/types.rs",
            "LOG_MSG_BYTES",
            frsba_wire::LOG_MSG_BYTES as i128,
        ),
        (
            "shared/wire/src/types.rs",
            "LOG_NAME_BYTES",
            frsba_wire::LOG_NAME_BYTES as i128,
        ),
    ];
    for (path, name, value) in compiled {
        if src.int(name) != Some(value) {
            return Err(Error::Constant {
                name,
                path,
                source_value: format!("{:?}", src.int(name)),
                compiled: value.to_string(),
            });
        }
    }
    Ok(())
}

/// The mirrors and the docs table from the Rust types.
pub fn generate() -> Result<Generated, Error> {
    let src = source::parse(source::FILES)?;
    check_constants(&src)?;
    let types = layout::all();
    Ok(Generated {
        wire_py: render::wire_py(&types, &src)?,
        docs_table: render::docs_table(&types, &src)?,
        types,
    })
}

fn read(path: &Path) -> Result<String, Error> {
    std::fs::read_to_string(path).map_err(|source| Error::Read {
        path: path.to_path_buf(),
        source,
    })
}

fn write(path: &Path, text: &str) -> Result<(), Error> {
    std::fs::write(path, text).map_err(|source| Error::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// Write `python/frsba/wire.py`, and the table of docs/python.md when that file has its
/// markers. Returns the paths written.
pub fn write_all(root: &Path, g: &Generated) -> Result<Vec<PathBuf>, Error> {
    let py = root.join(render::WIRE_PY);
    write(&py, &g.wire_py)?;
    let mut written = vec![py];
    let docs = root.join(render::DOCS);
    if docs.is_file() {
        let text = read(&docs)?;
        let new = render::with_docs_table(&text, &g.docs_table)
            .ok_or_else(|| Error::NoDocsMarkers { path: docs.clone() })?;
        if new != text {
            write(&docs, &new)?;
        }
        written.push(docs);
    }
    Ok(written)
}

/// The mirrors in `file` equal what the Rust types give.
pub fn check_file(file: &Path, g: &Generated) -> Result<(), Error> {
    let drifts = check::compare(&g.wire_py, &read(file)?);
    if drifts.is_empty() {
        Ok(())
    } else {
        Err(Error::Drift {
            path: file.to_path_buf(),
            drifts,
        })
    }
}

/// `--check`: the committed wire.py (and docs/python.md's table) equal what the Rust types give.
pub fn check_all(root: &Path, g: &Generated) -> Result<(), Error> {
    check_file(&root.join(render::WIRE_PY), g)?;
    let docs = root.join(render::DOCS);
    if docs.is_file() {
        let text = read(&docs)?;
        let new = render::with_docs_table(&text, &g.docs_table)
            .ok_or_else(|| Error::NoDocsMarkers { path: docs.clone() })?;
        if new != text {
            return Err(Error::Drift {
                path: docs,
                drifts: vec![check::Drift {
                    item: "the wire types' table".into(),
                    field: None,
                    what: "differs from the generated one".into(),
                }],
            });
        }
    }
    Ok(())
}

/// `--layout-json`: what a Python test compares the ctypes classes with.
pub fn layout_json(g: &Generated) -> serde_json::Value {
    let (name, size, align) = layout::user_header_detail();
    serde_json::json!({
        "types": g.types,
        "topic_types": layout::TOPIC_TYPES.iter().map(|(t, ty)| serde_json::json!({"topic": t, "type": ty})).collect::<Vec<_>>(),
        "user_header": {"type_name": name, "size": size, "align": align},
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The layout test of the committed mirrors: `cargo test` fails when a wire type changed
    /// and `python/frsba/wire.py` was not regenerated, naming the type and the field.
    #[test]
    fn the_committed_mirrors_are_those_the_rust_types_give() {
        let g = generate().unwrap();
        if let Err(e) = check_all(&repo_root(), &g) {
            panic!("{e}");
        }
    }

    #[test]
    fn the_layout_json_holds_every_type_with_its_offsets() {
        let g = generate().unwrap();
        let j = layout_json(&g);
        let coil = j["types"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["name"] == "CoilSample")
            .unwrap();
        assert_eq!(coil["size"], 240);
        assert_eq!(coil["type_name"], "frsba::CoilSample");
        let f = coil["fields"].as_array().unwrap();
        assert_eq!(f[3]["name"], "edge_time_s");
        assert_eq!(
            f[3]["offset"],
            core::mem::offset_of!(frsba_wire::CoilSample, edge_time_s)
        );
    }
}

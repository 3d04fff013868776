//! The Python text of the mirrors (`python/frsba/wire.py`) and the table of docs/python.md,
//! from the compiled layout ([`crate::layout`]) and what the source says ([`crate::source`]).

use std::fmt::Write as _;

use crate::layout::{self, FieldType, TypeLayout};
use crate::source::{Source, SourceStruct, Value};

/// Where the generated files go, from the repository root.
pub const WIRE_PY: &str = "python/frsba/wire.py";
pub const DOCS: &str = "docs/python.md";
/// The lines between which docs/python.md holds the generated table.
pub const DOCS_BEGIN: &str =
    "<!-- wire-mirrors:types begin (generated: cargo run --release -p frsba-wire-mirrors) -->";
pub const DOCS_END: &str = "<!-- wire-mirrors:types end -->";

/// Why the mirrors cannot be written.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RenderError {
    #[error("{ty}.{field}: {what}")]
    Field {
        ty: String,
        field: String,
        what: String,
    },
    #[error("{ty}: {what}")]
    Type { ty: String, what: String },
}

/// The ctypes name of a primitive.
fn ctype(prim: &str) -> Option<&'static str> {
    Some(match prim {
        "bool" => "ctypes.c_bool",
        "u8" => "ctypes.c_uint8",
        "u16" => "ctypes.c_uint16",
        "u32" => "ctypes.c_uint32",
        "u64" => "ctypes.c_uint64",
        "i8" => "ctypes.c_int8",
        "i16" => "ctypes.c_int16",
        "i32" => "ctypes.c_int32",
        "i64" => "ctypes.c_int64",
        "f32" => "ctypes.c_float",
        "f64" => "ctypes.c_double",
        _ => return None,
    })
}

/// `ctypes.c_double * 8 * 2` for `[[f64; 8]; 2]`; a nested wire type by its class name.
fn ctype_expr(t: &FieldType, known: &[&str]) -> Option<String> {
    let mut s = match ctype(&t.element) {
        Some(c) => c.to_string(),
        None if known.contains(&t.element.as_str()) => t.element.clone(),
        None => return None,
    };
    for n in t.dims.iter().rev() {
        write!(s, " * {n}").ok()?;
    }
    Some(s)
}

/// Rust doc text for Python: intra-doc links lose their brackets.
fn plain(doc: &str) -> String {
    doc.replace("[`", "`").replace("`]", "`")
}

/// Words of `text` in lines of at most `width` characters, each starting with `indent`.
fn wrap(text: &str, indent: &str, width: usize) -> Vec<String> {
    let mut lines = Vec::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        if !line.is_empty()
            && indent.len() + line.chars().count() + 1 + word.chars().count() > width
        {
            lines.push(format!("{indent}{line}"));
            line.clear();
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(word);
    }
    if !line.is_empty() {
        lines.push(format!("{indent}{line}"));
    }
    lines
}

fn docstring(out: &mut String, indent: &str, paragraphs: &[String]) {
    let esc = |s: &str| s.replace('\\', "\\\\").replace("\"\"\"", "\\\"\\\"\\\"");
    let mut lines: Vec<String> = Vec::new();
    for p in paragraphs.iter().filter(|p| !p.trim().is_empty()) {
        if !lines.is_empty() {
            lines.push(String::new());
        }
        for l in p.lines() {
            // A list item's continuation lines are indented under its text.
            let mut wrapped = wrap(&esc(l), "", 92 - indent.len()).into_iter();
            if let Some(first) = wrapped.next() {
                lines.push(first);
            }
            let hang = if l.starts_with("- ") { "  " } else { "" };
            lines.extend(wrapped.map(|w| format!("{hang}{w}")));
        }
    }
    match lines.as_slice() {
        [] => writeln!(out, "{indent}\"\"\"\"\"\"").ok(),
        [one] => writeln!(out, "{indent}\"\"\"{one}\"\"\"").ok(),
        [first, rest @ ..] => {
            writeln!(out, "{indent}\"\"\"{first}").ok();
            for l in rest {
                if l.is_empty() {
                    out.push('\n');
                } else {
                    writeln!(out, "{indent}{l}").ok();
                }
            }
            writeln!(out, "{indent}\"\"\"").ok()
        }
    };
}

/// `doc (where)`, or `(where)` alone.
fn with_origin(doc: &str, origin: &str) -> String {
    let doc = plain(doc);
    if doc.is_empty() {
        format!("({origin})")
    } else {
        format!("{doc} ({origin})")
    }
}

fn py_value(v: &Value) -> String {
    match v {
        Value::Int(i) => i.to_string(),
        Value::Float(f) => format!("{f:?}"),
        Value::Str(s) => format!("{s:?}"),
        Value::StrList(l) => {
            let items: Vec<String> = l.iter().map(|s| format!("{s:?}")).collect();
            if items.len() == 1 {
                format!("({},)", items[0])
            } else {
                format!("({})", items.join(", "))
            }
        }
    }
}

fn comment(out: &mut String, indent: &str, doc: &str) {
    for l in wrap(&plain(doc), &format!("{indent}#: "), 96) {
        out.push_str(&l);
        out.push('\n');
    }
}

/// The source of a compiled type, field docs and all.
fn source_of<'a>(src: &'a Source, t: &TypeLayout) -> Result<&'a SourceStruct, RenderError> {
    let s = src.struct_named(t.name).ok_or_else(|| RenderError::Type {
        ty: t.name.to_string(),
        what: "not found as a #[repr(C)] struct in the source files".into(),
    })?;
    let names: Vec<&str> = s.fields.iter().map(|f| f.name.as_str()).collect();
    let compiled: Vec<&str> = t.fields.iter().map(|f| f.name).collect();
    if names != compiled {
        return Err(RenderError::Type {
            ty: t.name.to_string(),
            what: format!("the source declares {names:?}, the compiled type has {compiled:?}"),
        });
    }
    if s.type_name.as_deref() != Some(t.type_name.as_str()) {
        return Err(RenderError::Type {
            ty: t.name.to_string(),
            what: format!(
                "#[type_name] {:?} in the source, {:?} compiled",
                s.type_name, t.type_name
            ),
        });
    }
    Ok(s)
}

/// The text of `python/frsba/wire.py`.
pub fn wire_py(types: &[TypeLayout], src: &Source) -> Result<String, RenderError> {
    let mut out = String::new();
    let files: Vec<&str> = crate::source::FILES.iter().map(|f| f.path).collect();
    out.push_str(
        "# Generated by tools/wire-mirrors (cargo run --release -p frsba-wire-mirrors) from\n",
    );
    for f in &files {
        writeln!(out, "# {f}").ok();
    }
    out.push_str(
        "# and the compiled types' layout. Do not edit: change the Rust types and regenerate;\n\
         # `cargo run --release -p frsba-wire-mirrors -- --check` (and cargo test) fail while it\n\
         # differs.\n",
    );
    docstring(
        &mut out,
        "",
        &[
            "ctypes mirrors of frsba's wire types, their codes, the topic names and the bus \
             constants."
                .into(),
            "Every sample class has the Rust type's size, alignment and field offsets (padding \
             fields included) and a `type_name()` returning the Rust `#[type_name]`: iceoryx2's \
             Python bindings take a payload's type name from it, so a Python port opens the same \
             service as the Rust services."
                .into(),
        ],
    );
    out.push_str("\nimport ctypes\nfrom enum import IntEnum\n\n");

    // Constants of the files, in file order.
    for (path, c) in &src.consts {
        out.push('\n');
        comment(&mut out, "", &with_origin(&c.doc, path));
        writeln!(out, "{} = {}", c.name, py_value(&c.value)).ok();
    }
    for (path, name) in &src.not_mirrored {
        if name == "LOSSLESS_PATIENCE" {
            out.push('\n');
            comment(
                &mut out,
                "",
                &format!(
                    "How long a lossless (lockstep) publisher waits for a full subscriber queue, s \
                     ({path}: LOSSLESS_PATIENCE)."
                ),
            );
            writeln!(
                out,
                "LOSSLESS_PATIENCE_S = {:?}",
                frsba_wire::bus::LOSSLESS_PATIENCE.as_secs_f64()
            )
            .ok();
        }
    }
    for f in &src.formats {
        out.push_str("\n\n");
        let params: Vec<String> = f.params.iter().map(|p| format!("{p}: str")).collect();
        writeln!(out, "def {}({}) -> str:", f.name, params.join(", ")).ok();
        docstring(&mut out, "    ", &[with_origin(&f.doc, f.path)]);
        writeln!(out, "    return f{:?}", f.template).ok();
    }

    // Namespaces (`topic`, `names`, `log_level`).
    for ns in &src.namespaces {
        out.push_str("\n\n");
        writeln!(out, "class {}:", ns.name).ok();
        docstring(&mut out, "    ", &[with_origin(&ns.doc, ns.path)]);
        out.push('\n');
        for (i, c) in ns.consts.iter().enumerate() {
            if !c.doc.is_empty() {
                if i > 0 {
                    out.push('\n');
                }
                comment(&mut out, "    ", &c.doc);
            }
            let value = py_value(&c.value);
            if value.len() + c.name.len() + 7 > 96 {
                // A long tuple: one item a line.
                if let Value::StrList(items) = &c.value {
                    writeln!(out, "    {} = (", c.name).ok();
                    for item in items {
                        writeln!(out, "        {item:?},").ok();
                    }
                    out.push_str("    )\n");
                    continue;
                }
            }
            writeln!(out, "    {} = {value}", c.name).ok();
        }
    }

    // Enums.
    for e in &src.enums {
        out.push_str("\n\n");
        writeln!(out, "class {}(IntEnum):", e.name).ok();
        docstring(
            &mut out,
            "    ",
            &[with_origin(
                &e.doc,
                &format!("`#[repr({})]`, {}", e.repr, e.path),
            )],
        );
        out.push('\n');
        for (name, value, doc) in &e.variants {
            if !doc.is_empty() {
                comment(&mut out, "    ", doc);
            }
            writeln!(out, "    {} = {value}", screaming(name)).ok();
        }
    }

    // Structs.
    let known: Vec<&str> = types.iter().map(|t| t.name).collect();
    for t in types {
        let s = source_of(src, t)?;
        out.push_str("\n\n");
        writeln!(out, "class {}(ctypes.Structure):", t.name).ok();
        let mut paras = vec![plain(&s.doc)];
        paras.push(format!(
            "{} bytes, aligned to {}; iceoryx2 type name `{}` ({}).",
            t.size, t.align, t.type_name, s.path
        ));
        let fdocs: Vec<String> = s
            .fields
            .iter()
            .filter(|f| !f.doc.is_empty())
            .map(|f| format!("- {}: {}", f.name, plain(&f.doc)))
            .collect();
        if !fdocs.is_empty() {
            paras.push(fdocs.join("\n"));
        }
        docstring(&mut out, "    ", &paras);
        out.push_str("\n    _fields_ = [\n");
        let mut end = 0;
        for (f, sf) in t.fields.iter().zip(&s.fields) {
            let field_err = |what: String| RenderError::Field {
                ty: t.name.to_string(),
                field: f.name.to_string(),
                what,
            };
            if f.offset > end {
                // Padding the compiler added: an explicit field keeps the offsets.
                writeln!(
                    out,
                    "        (\"_gap_{end}\", ctypes.c_uint8 * {}),  # offset {end}, {} bytes of implicit padding",
                    f.offset - end,
                    f.offset - end
                )
                .ok();
            } else if f.offset < end {
                return Err(field_err(format!(
                    "offset {} overlaps the field before",
                    f.offset
                )));
            }
            let ft = layout::field_type(f.rust).map_err(field_err)?;
            let expr = ctype_expr(&ft, &known)
                .ok_or_else(|| field_err(format!("no ctypes type for `{}`", f.rust)))?;
            let note = if sf.skip {
                ", padding"
            } else if sf.with.as_deref() == Some("nul_text") {
                ", NUL-padded UTF-8 (text_of, set_text)"
            } else {
                ""
            };
            writeln!(
                out,
                "        (\"{}\", {expr}),  # offset {}, {} bytes{note}",
                f.name, f.offset, f.size
            )
            .ok();
            end = f.offset + f.size;
        }
        if t.size > end {
            writeln!(
                out,
                "        (\"_gap_{end}\", ctypes.c_uint8 * {}),  # offset {end}, {} bytes of implicit padding",
                t.size - end,
                t.size - end
            )
            .ok();
        }
        out.push_str("    ]\n\n");
        out.push_str("    @staticmethod\n    def type_name() -> str:\n");
        writeln!(out, "        return {:?}", t.type_name).ok();
    }

    // Tables.
    out.push_str("\n\n#: Every wire type, nested ones first.\nTYPES = (\n");
    for t in types {
        writeln!(out, "    {},", t.name).ok();
    }
    out.push_str(")\n\n#: The type each topic carries.\nTOPIC_TYPES = {\n");
    for (topic, ty) in layout::TOPIC_TYPES {
        writeln!(out, "    {topic:?}: {ty},").ok();
    }
    out.push_str("}\n");
    out.push_str(
        "\n\ndef text_of(field) -> str:\n    \"\"\"The text of a NUL-padded UTF-8 byte array \
         field (`LogSample.msg`, `EpisodeSample.trajectory`).\"\"\"\n    raw = bytes(field)\n    \
         return raw.split(b\"\\0\", 1)[0].decode(\"utf-8\", errors=\"ignore\")\n",
    );
    out.push_str(
        "\n\ndef set_text(field, text: str) -> None:\n    \"\"\"Store `text` in a NUL-padded \
         byte array field, cut at a character boundary (as the Rust `nul_text::fill`).\"\"\"\n    \
         data = text.encode(\"utf-8\")[: len(field)]\n    \
         data = data.decode(\"utf-8\", errors=\"ignore\").encode(\"utf-8\")\n    \
         ctypes.memset(ctypes.addressof(field), 0, len(field))\n    \
         ctypes.memmove(ctypes.addressof(field), data, len(data))\n",
    );
    Ok(out)
}

/// `OverPressure` → `OVER_PRESSURE` (Python's enum member style).
fn screaming(name: &str) -> String {
    let mut s = String::new();
    for (i, c) in name.chars().enumerate() {
        if c.is_uppercase() && i > 0 {
            s.push('_');
        }
        s.extend(c.to_uppercase());
    }
    s
}

/// The generated part of docs/python.md: the types, their topics and their fields.
pub fn docs_table(types: &[TypeLayout], src: &Source) -> Result<String, RenderError> {
    let mut out = String::new();
    out.push_str(DOCS_BEGIN);
    out.push_str("\n\n| class (`frsba.wire`) | topics | bytes | align | iceoryx2 type name |\n|---|---|---|---|---|\n");
    for t in types {
        let topics: Vec<String> = layout::TOPIC_TYPES
            .iter()
            .filter(|(_, ty)| *ty == t.name)
            .map(|(topic, _)| format!("`{topic}`"))
            .collect();
        let topics = if topics.is_empty() {
            "(nested)".to_string()
        } else {
            topics.join(", ")
        };
        writeln!(
            out,
            "| `{}` | {topics} | {} | {} | `{}` |",
            t.name, t.size, t.align, t.type_name
        )
        .ok();
    }
    let known: Vec<&str> = types.iter().map(|t| t.name).collect();
    for t in types {
        let s = source_of(src, t)?;
        writeln!(out, "\n**`{}`** — {}\n", t.name, plain(&s.doc)).ok();
        out.push_str("| field | offset | bytes | ctypes | meaning |\n|---|---|---|---|---|\n");
        for (f, sf) in t.fields.iter().zip(&s.fields) {
            let ft = layout::field_type(f.rust).map_err(|what| RenderError::Field {
                ty: t.name.to_string(),
                field: f.name.to_string(),
                what,
            })?;
            let expr = ctype_expr(&ft, &known)
                .unwrap_or_default()
                .replace("ctypes.", "");
            let doc = if sf.skip {
                "padding".to_string()
            } else {
                plain(&sf.doc).replace('|', "\\|")
            };
            writeln!(
                out,
                "| `{}` | {} | {} | `{expr}` | {doc} |",
                f.name, f.offset, f.size
            )
            .ok();
        }
    }
    out.push('\n');
    out.push_str(DOCS_END);
    Ok(out)
}

/// `text` with its generated part replaced by `table`; `None` without the markers.
pub fn with_docs_table(text: &str, table: &str) -> Option<String> {
    let begin = text.find(DOCS_BEGIN)?;
    let end = text[begin..].find(DOCS_END)? + begin + DOCS_END.len();
    Some(format!("{}{table}{}", &text[..begin], &text[end..]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enum_members_and_array_types_read_as_python_does() {
        assert_eq!(screaming("OverPressure"), "OVER_PRESSURE");
        assert_eq!(screaming("Pid"), "PID");
        let t = layout::field_type("[[f64; 8]; 2]").unwrap();
        assert_eq!(
            ctype_expr(&t, &[]).as_deref(),
            Some("ctypes.c_double * 8 * 2")
        );
        let h = layout::field_type("frsba_wire::types::Header").unwrap();
        assert_eq!(ctype_expr(&h, &["Header"]).as_deref(), Some("Header"));
        assert_eq!(ctype_expr(&h, &[]), None);
    }

    #[test]
    fn docs_tables_are_replaced_between_their_markers() {
        let text = format!("a\n{DOCS_BEGIN}\nold\n{DOCS_END}\nb\n");
        assert_eq!(
            with_docs_table(&text, "NEW").as_deref(),
            Some("a\nNEW\nb\n")
        );
        assert_eq!(with_docs_table("no markers", "NEW"), None);
    }
}

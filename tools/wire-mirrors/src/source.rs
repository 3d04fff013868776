//! What the Rust source says that the compiled types do not: field names in declaration order
//! with their declared types (padding skipped by serde included), `with` fields, doc comments,
//! the variants of the wire enums and the constants, parsed with `syn` from the source files
//! the generator is compiled with (each crate's `source_text`, an `include_str!`: a change there
//! rebuilds it).

use quote::ToTokens;
use syn::{Attribute, Expr, Fields, Item, Lit, Meta, Type, UnOp};

/// A source file and what the mirrors take from it.
#[derive(Debug, Clone, Copy)]
pub struct SourceFile {
    /// Path from the repository root (for messages and the generated header).
    pub path: &'static str,
    pub text: &'static str,
    /// Which top-level constants to mirror.
    pub consts: Select,
    /// Which top-level `#[repr(u…)]` enums to mirror.
    pub enums: Select,
    /// Inline `pub mod`s whose constants become a Python namespace.
    pub modules: &'static [&'static str],
    /// Functions that only `format!` their arguments into a name (`doorbell_name`).
    pub formats: &'static [&'static str],
}

/// A choice of items by name.
#[derive(Debug, Clone, Copy)]
pub enum Select {
    All,
    Only(&'static [&'static str]),
}

impl Select {
    fn takes(&self, name: &str) -> bool {
        match self {
            Select::All => true,
            Select::Only(names) => names.contains(&name),
        }
    }
}

/// The files the mirrors come from.
pub const FILES: &[SourceFile] = &[
    SourceFile {
        path: "shared/wire/src/types.rs",
        text: frsba_wire::source_text::TYPES,
        consts: Select::All,
        enums: Select::All,
        modules: &["log_level"],
        formats: &[],
    },
    SourceFile {
        path: "shared/wire/src/lib.rs",
        text: frsba_wire::source_text::LIB,
        consts: Select::Only(&[]),
        enums: Select::Only(&[]),
        modules: &["topic"],
        formats: &[],
    },
    SourceFile {
        path: "shared/wire/src/bus.rs",
        text: frsba_wire::source_text::BUS,
        consts: Select::All,
        enums: Select::All,
        modules: &[],
        formats: &["doorbell_name"],
    },
    SourceFile {
        path: "shared/pipeline/src/lib.rs",
        text: frsba_pipeline::source_text::LIB,
        consts: Select::Only(&[]),
        enums: Select::Only(&[]),
        modules: &["names"],
        formats: &[],
    },
    SourceFile {
        path: "shared/valve/src/safety.rs",
        text: frsba_valve::source_text::SAFETY,
        consts: Select::Only(&["MODE_CHARGE", "MODE_EXHAUST", "MODE_HOLD"]),
        enums: Select::Only(&["SafetyState", "Reject"]),
        modules: &[],
        formats: &[],
    },
];

/// A parse failure, naming the file and the item.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{path}: {item}: {what}")]
pub struct SourceError {
    pub path: String,
    pub item: String,
    pub what: String,
}

fn error(path: &str, item: &str, what: impl Into<String>) -> SourceError {
    SourceError {
        path: path.to_string(),
        item: item.to_string(),
        what: what.into(),
    }
}

/// A field as declared.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceField {
    pub name: String,
    /// The declared type, as parsed.
    pub ty: Type,
    /// `#[serde(skip)]`: padding, absent from the serialized form.
    pub skip: bool,
    /// `#[serde(with = "…")]`: the module named.
    pub with: Option<String>,
    pub doc: String,
}

/// A `#[repr(C)]` struct.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceStruct {
    pub path: &'static str,
    pub name: String,
    /// The `#[type_name("…")]` attribute.
    pub type_name: Option<String>,
    pub doc: String,
    pub fields: Vec<SourceField>,
}

/// A `#[repr(u…)]` enum with literal discriminants.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceEnum {
    pub path: &'static str,
    pub name: String,
    pub repr: String,
    pub doc: String,
    pub variants: Vec<(String, i128, String)>,
}

/// A constant's value.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(untagged)]
pub enum Value {
    Int(i128),
    Float(f64),
    Str(String),
    StrList(Vec<String>),
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SourceConst {
    pub name: String,
    pub value: Value,
    pub doc: String,
}

/// An inline module of constants (`topic`, `names`, `log_level`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Namespace {
    pub path: &'static str,
    pub name: String,
    pub doc: String,
    pub consts: Vec<SourceConst>,
}

/// A function whose body is one `format!("…{arg}…")` of its arguments.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SourceFormat {
    pub path: &'static str,
    pub name: String,
    pub params: Vec<String>,
    /// The format string: every `{…}` in it is a parameter.
    pub template: String,
    pub doc: String,
}

/// Everything parsed.
#[derive(Debug, Clone, Default)]
pub struct Source {
    pub structs: Vec<SourceStruct>,
    pub enums: Vec<SourceEnum>,
    /// Top-level constants, by file order.
    pub consts: Vec<(&'static str, SourceConst)>,
    pub namespaces: Vec<Namespace>,
    pub formats: Vec<SourceFormat>,
    /// Constants that are not mirrored because their value is not a literal or a sum of
    /// literals and constants (`LOSSLESS_PATIENCE`, a `Duration`): file and name.
    pub not_mirrored: Vec<(&'static str, String)>,
}

impl Source {
    /// The integer constant `name` of any parsed file (array lengths, sums).
    pub fn int(&self, name: &str) -> Option<i128> {
        self.consts.iter().find_map(|(_, c)| match c.value {
            Value::Int(v) if c.name == name => Some(v),
            _ => None,
        })
    }

    pub fn struct_named(&self, name: &str) -> Option<&SourceStruct> {
        self.structs.iter().find(|s| s.name == name)
    }
}

/// Parse every file of `files`.
pub fn parse(files: &[SourceFile]) -> Result<Source, SourceError> {
    let mut src = Source::default();
    let mut pending = Vec::new();
    for f in files {
        parse_file(f, &mut src, &mut pending)?;
    }
    // A constant may use one declared after it (`HISTORY` uses `SINK_HEADROOM`): resolve until
    // nothing more resolves.
    loop {
        let (resolved, rest): (Vec<_>, Vec<_>) = pending
            .into_iter()
            .map(|(path, c): (&'static str, syn::ItemConst)| {
                let value = const_value(&src, &[], &c.expr);
                (path, c, value)
            })
            .partition(|(_, _, v)| v.is_some());
        let progress = !resolved.is_empty();
        for (path, c, value) in resolved {
            if let Some(value) = value {
                src.consts.push((
                    path,
                    SourceConst {
                        name: c.ident.to_string(),
                        value,
                        doc: doc_of(&c.attrs),
                    },
                ));
            }
        }
        pending = rest.into_iter().map(|(p, c, _)| (p, c)).collect();
        if !progress {
            break;
        }
    }
    src.not_mirrored = pending
        .into_iter()
        .map(|(p, c)| (p, c.ident.to_string()))
        .collect();
    for f in files {
        if let Select::Only(names) = f.consts {
            for n in names {
                if !src.consts.iter().any(|(p, c)| *p == f.path && c.name == *n) {
                    return Err(error(f.path, n, "constant not found (or not a literal)"));
                }
            }
        }
    }
    Ok(src)
}

fn doc_of(attrs: &[Attribute]) -> String {
    let lines: Vec<String> = attrs
        .iter()
        .filter_map(|a| match &a.meta {
            Meta::NameValue(nv) if nv.path.is_ident("doc") => match &nv.value {
                Expr::Lit(l) => match &l.lit {
                    Lit::Str(s) => Some(s.value().trim().to_string()),
                    _ => None,
                },
                _ => None,
            },
            _ => None,
        })
        .collect();
    lines.join(" ").trim().to_string()
}

/// The argument of `#[repr(…)]`, if any.
fn repr_of(attrs: &[Attribute]) -> Option<String> {
    attrs.iter().find_map(|a| {
        if a.path().is_ident("repr") {
            a.parse_args::<syn::Ident>().ok().map(|i| i.to_string())
        } else {
            None
        }
    })
}

fn is_cfg_test(attrs: &[Attribute]) -> bool {
    attrs
        .iter()
        .any(|a| a.path().is_ident("cfg") && a.meta.to_token_stream().to_string().contains("test"))
}

fn parse_file(
    f: &SourceFile,
    src: &mut Source,
    pending: &mut Vec<(&'static str, syn::ItemConst)>,
) -> Result<(), SourceError> {
    let file = syn::parse_file(f.text).map_err(|e| error(f.path, "file", e.to_string()))?;
    for item in &file.items {
        match item {
            Item::Struct(s) if repr_of(&s.attrs).as_deref() == Some("C") => {
                src.structs.push(parse_struct(f.path, s)?);
            }
            Item::Enum(e) if f.enums.takes(&e.ident.to_string()) => {
                if let Some(en) = parse_enum(f.path, e)? {
                    src.enums.push(en);
                }
            }
            Item::Const(c) if f.consts.takes(&c.ident.to_string()) => {
                pending.push((f.path, c.clone()));
            }
            Item::Fn(func) if f.formats.contains(&func.sig.ident.to_string().as_str()) => {
                src.formats.push(parse_format(f.path, func)?);
            }
            Item::Mod(m)
                if !is_cfg_test(&m.attrs) && f.modules.contains(&m.ident.to_string().as_str()) =>
            {
                let name = m.ident.to_string();
                let Some((_, items)) = &m.content else {
                    return Err(error(f.path, &name, "not an inline module"));
                };
                let mut consts: Vec<SourceConst> = Vec::new();
                for it in items {
                    if let Item::Const(c) = it {
                        let cname = c.ident.to_string();
                        let value = const_value(src, &consts, &c.expr).ok_or_else(|| {
                            error(
                                f.path,
                                &format!("{name}::{cname}"),
                                "value is not a literal, a sum or an array of constants",
                            )
                        })?;
                        consts.push(SourceConst {
                            name: cname,
                            value,
                            doc: doc_of(&c.attrs),
                        });
                    }
                }
                src.namespaces.push(Namespace {
                    path: f.path,
                    name,
                    doc: doc_of(&m.attrs),
                    consts,
                });
            }
            _ => {}
        }
    }
    for wanted in f.modules {
        if !src
            .namespaces
            .iter()
            .any(|n| n.path == f.path && n.name == *wanted)
        {
            return Err(error(f.path, wanted, "module not found"));
        }
    }
    for wanted in f.formats {
        if !src
            .formats
            .iter()
            .any(|x| x.path == f.path && x.name == *wanted)
        {
            return Err(error(f.path, wanted, "function not found"));
        }
    }
    if let Select::Only(names) = f.enums {
        for n in names {
            if !src.enums.iter().any(|e| e.path == f.path && e.name == *n) {
                return Err(error(f.path, n, "enum not found (or not #[repr(u…)])"));
            }
        }
    }
    Ok(())
}

fn parse_format(path: &'static str, func: &syn::ItemFn) -> Result<SourceFormat, SourceError> {
    let name = func.sig.ident.to_string();
    let fail = |what: &str| error(path, &name, what);
    let params = func
        .sig
        .inputs
        .iter()
        .map(|a| match a {
            syn::FnArg::Typed(t) => match &*t.pat {
                syn::Pat::Ident(i) => Ok(i.ident.to_string()),
                _ => Err(fail("a parameter that is not a plain name")),
            },
            syn::FnArg::Receiver(_) => Err(fail("a method, not a function")),
        })
        .collect::<Result<Vec<_>, _>>()?;
    let [syn::Stmt::Expr(Expr::Macro(m), None)] = func.block.stmts.as_slice() else {
        return Err(fail("its body is not one `format!(…)`"));
    };
    if !m.mac.path.is_ident("format") {
        return Err(fail("its body is not one `format!(…)`"));
    }
    let template: syn::LitStr = m.mac.parse_body().map_err(|e| {
        fail(&format!(
            "format!'s argument is not one string literal: {e}"
        ))
    })?;
    let template = template.value();
    // Every `{…}` must be a parameter: the Python f-string then reads the same.
    let mut rest = template.as_str();
    while let Some(open) = rest.find('{') {
        let close = rest[open..]
            .find('}')
            .ok_or_else(|| fail("an unclosed `{` in the format string"))?;
        let arg = &rest[open + 1..open + close];
        if !params.iter().any(|p| p == arg) {
            return Err(fail(&format!("`{{{arg}}}` is not a parameter")));
        }
        rest = &rest[open + close + 1..];
    }
    Ok(SourceFormat {
        path,
        name,
        params,
        template,
        doc: doc_of(&func.attrs),
    })
}

fn parse_struct(path: &'static str, s: &syn::ItemStruct) -> Result<SourceStruct, SourceError> {
    let name = s.ident.to_string();
    let type_name = s.attrs.iter().find_map(|a| {
        if a.path().is_ident("type_name") {
            a.parse_args::<syn::LitStr>().ok().map(|l| l.value())
        } else {
            None
        }
    });
    let Fields::Named(named) = &s.fields else {
        return Err(error(
            path,
            &name,
            "a #[repr(C)] wire struct must have named fields",
        ));
    };
    let mut fields = Vec::new();
    for fd in &named.named {
        let fname = fd.ident.as_ref().map(|i| i.to_string()).unwrap_or_default();
        let mut skip = false;
        let mut with = None;
        for a in fd.attrs.iter().filter(|a| a.path().is_ident("serde")) {
            a.parse_nested_meta(|meta| {
                if meta.path.is_ident("skip") {
                    skip = true;
                    Ok(())
                } else if meta.path.is_ident("with") {
                    let lit: syn::LitStr = meta.value()?.parse()?;
                    with = Some(lit.value());
                    Ok(())
                } else {
                    Err(meta.error("serde attribute the mirrors cannot follow"))
                }
            })
            .map_err(|e| error(path, &format!("{name}.{fname}"), e.to_string()))?;
        }
        fields.push(SourceField {
            name: fname,
            ty: fd.ty.clone(),
            skip,
            with,
            doc: doc_of(&fd.attrs),
        });
    }
    Ok(SourceStruct {
        path,
        name,
        type_name,
        doc: doc_of(&s.attrs),
        fields,
    })
}

fn parse_enum(path: &'static str, e: &syn::ItemEnum) -> Result<Option<SourceEnum>, SourceError> {
    let name = e.ident.to_string();
    let Some(repr) = repr_of(&e.attrs).filter(|r| r.starts_with('u') || r.starts_with('i')) else {
        return Ok(None);
    };
    let mut variants = Vec::new();
    for v in &e.variants {
        let vname = v.ident.to_string();
        let value = match &v.discriminant {
            Some((_, expr)) => int_literal(expr),
            None => None,
        }
        .ok_or_else(|| {
            error(
                path,
                &format!("{name}::{vname}"),
                "a wire enum's variants need literal discriminants",
            )
        })?;
        variants.push((vname, value, doc_of(&v.attrs)));
    }
    Ok(Some(SourceEnum {
        path,
        name,
        repr,
        doc: doc_of(&e.attrs),
        variants,
    }))
}

fn int_literal(expr: &Expr) -> Option<i128> {
    match expr {
        Expr::Lit(l) => match &l.lit {
            Lit::Int(i) => i.base10_parse().ok(),
            _ => None,
        },
        Expr::Unary(u) if matches!(u.op, UnOp::Neg(_)) => int_literal(&u.expr).map(|v| -v),
        _ => None,
    }
}

/// A constant's value: a literal, a `+ - * /` of integer literals and constants, or an array
/// of string constants of the same module.
fn const_value(src: &Source, module: &[SourceConst], expr: &Expr) -> Option<Value> {
    match expr {
        Expr::Lit(l) => match &l.lit {
            Lit::Int(i) => i.base10_parse().ok().map(Value::Int),
            Lit::Float(f) => f.base10_parse().ok().map(Value::Float),
            Lit::Str(s) => Some(Value::Str(s.value())),
            _ => None,
        },
        Expr::Path(p) => {
            let name = p.path.get_ident()?.to_string();
            module
                .iter()
                .find(|c| c.name == name)
                .map(|c| c.value.clone())
                .or_else(|| src.int(&name).map(Value::Int))
        }
        Expr::Paren(p) => const_value(src, module, &p.expr),
        Expr::Binary(b) => {
            let (Value::Int(l), Value::Int(r)) = (
                const_value(src, module, &b.left)?,
                const_value(src, module, &b.right)?,
            ) else {
                return None;
            };
            match b.op {
                syn::BinOp::Add(_) => l.checked_add(r),
                syn::BinOp::Sub(_) => l.checked_sub(r),
                syn::BinOp::Mul(_) => l.checked_mul(r),
                syn::BinOp::Div(_) => l.checked_div(r),
                _ => None,
            }
            .map(Value::Int)
        }
        Expr::Array(a) => a
            .elems
            .iter()
            .map(|e| match const_value(src, module, e)? {
                Value::Str(s) => Some(s),
                _ => None,
            })
            .collect::<Option<Vec<_>>>()
            .map(Value::StrList),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one(text: &'static str) -> Result<Source, SourceError> {
        parse(&[SourceFile {
            path: "t.rs",
            text,
            consts: Select::All,
            enums: Select::All,
            modules: &["m"],
            formats: &["bell"],
        }])
    }

    #[test]
    fn fields_padding_text_enums_and_constants_are_read() {
        let src = one(
            r#"
            /// Doc.
            pub const N: usize = 4;
            pub const M: usize = N * 2 - 1;
            pub const D: std::time::Duration = std::time::Duration::from_secs(1);
            pub mod m { pub const A: &str = "a"; pub const ALL: [&str; 1] = [A]; }
            /// Ring.
            pub fn bell(p: &str) -> String { format!("x/{p}") }
            #[repr(u8)] pub enum E { X = 1, Y = 3 }
            #[derive(Serialize)] #[type_name("t::S")] #[repr(C)]
            pub struct S { pub a: u8, #[serde(skip)] pub _pad: [u8; 3], #[serde(with = "nul_text")] pub t: [u8; N] }
            "#,
        )
        .unwrap();
        assert_eq!(src.int("N"), Some(4));
        assert_eq!(src.formats[0].template, "x/{p}");
        assert_eq!(src.formats[0].params, ["p"]);
        assert_eq!(src.int("M"), Some(7));
        assert_eq!(src.not_mirrored, [("t.rs", "D".to_string())]);
        assert_eq!(src.consts[0].1.doc, "Doc.");
        assert_eq!(
            src.namespaces[0].consts[1].value,
            Value::StrList(vec!["a".into()])
        );
        assert_eq!(
            src.enums[0].variants,
            [
                ("X".to_string(), 1, String::new()),
                ("Y".to_string(), 3, String::new())
            ]
        );
        let s = &src.structs[0];
        assert_eq!(s.type_name.as_deref(), Some("t::S"));
        assert!(s.fields[1].skip && s.fields[2].with.as_deref() == Some("nul_text"));
    }

    #[test]
    fn an_enum_without_literal_discriminants_and_a_missing_module_are_named() {
        let e =
            one(r#"pub mod m {} pub fn bell(p: &str) -> String { format!("{q}") }"#).unwrap_err();
        assert_eq!(
            (e.item.as_str(), e.what.as_str()),
            ("bell", "`{q}` is not a parameter")
        );
        let e = one(r#"pub mod m {} fn bell(p: &str) -> String { format!("{p}") } #[repr(u8)] pub enum E { X }"#).unwrap_err();
        assert_eq!(e.item, "E::X");
        let e =
            one(r#"pub mod other {} fn bell(p: &str) -> String { format!("{p}") }"#).unwrap_err();
        assert_eq!((e.path.as_str(), e.item.as_str()), ("t.rs", "m"));
        assert_eq!(e.what, "module not found");
    }
}

//! A YAML document as a tree that remembers where every key and value was written.
//!
//! Why not deserialize the YAML straight into the typed model: the file is process-compose's, so
//! it may hold keys that we accept and ignore, yet a misspelt key of ours must be reported with
//! its line. serde cannot tell where a key was, so we build this small tree from the parser's
//! marked events (yaml-rust2), check its keys against the schema ([`crate::schema`]), and only
//! then convert it to JSON for serde. Anchors, aliases and merge keys (`<<`) are resolved here,
//! duplicate keys are an error (as in process-compose's YAML library).

use std::collections::BTreeMap;

use yaml_rust2::parser::{Event, MarkedEventReceiver, Parser};
use yaml_rust2::scanner::{Marker, TScalarStyle};

/// A position in the source text: 1-based line and column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Mark {
    pub line: usize,
    pub column: usize,
}

impl Mark {
    fn from_marker(marker: Marker) -> Self {
        // yaml-rust2 counts lines from 1 and columns from 0.
        Self {
            line: marker.line(),
            column: marker.col() + 1,
        }
    }
}

/// One node of the document.
#[derive(Debug, Clone, PartialEq)]
pub enum Node {
    /// A scalar as written; `plain` is false for quoted and block scalars (always strings).
    Scalar {
        text: String,
        plain: bool,
        /// `!!str`, `!!int`, ... as the suffix after `!!` (only the YAML core tags are honoured).
        tag: Option<String>,
        mark: Mark,
    },
    Seq {
        items: Vec<Node>,
        mark: Mark,
    },
    Map {
        entries: Vec<Entry>,
        mark: Mark,
    },
}

/// A key and its value; keys must be scalars.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    pub key: String,
    pub key_mark: Mark,
    pub value: Node,
}

impl Node {
    pub fn mark(&self) -> Mark {
        match self {
            Node::Scalar { mark, .. } | Node::Seq { mark, .. } | Node::Map { mark, .. } => *mark,
        }
    }

    /// What kind of node this is, for error messages.
    pub fn kind_name(&self) -> &'static str {
        match self {
            Node::Scalar { .. } => match self.resolve() {
                Scalar::Null => "null",
                Scalar::Bool(_) => "a boolean",
                Scalar::Int(_) => "an integer",
                Scalar::Float(_) => "a number",
                Scalar::Str(_) => "a string",
            },
            Node::Seq { .. } => "a sequence",
            Node::Map { .. } => "a mapping",
        }
    }

    /// Resolve a scalar with the YAML 1.2 core schema (non-scalars resolve to `Null`).
    pub fn resolve(&self) -> Scalar {
        match self {
            Node::Scalar {
                text, plain, tag, ..
            } => resolve_scalar(text, *plain, tag.as_deref()),
            _ => Scalar::Null,
        }
    }

    /// Convert to JSON with the core schema, independent of any process-compose schema.
    pub fn to_json(&self) -> serde_json::Value {
        match self {
            Node::Scalar { .. } => self.resolve().to_json(),
            Node::Seq { items, .. } => {
                serde_json::Value::Array(items.iter().map(Node::to_json).collect())
            }
            Node::Map { entries, .. } => serde_json::Value::Object(
                entries
                    .iter()
                    .map(|e| (e.key.clone(), e.value.to_json()))
                    .collect(),
            ),
        }
    }
}

/// A resolved scalar value.
#[derive(Debug, Clone, PartialEq)]
pub enum Scalar {
    Null,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
}

impl Scalar {
    pub fn to_json(&self) -> serde_json::Value {
        match self {
            Scalar::Null => serde_json::Value::Null,
            Scalar::Bool(b) => serde_json::Value::Bool(*b),
            Scalar::Int(i) => serde_json::Value::from(*i),
            Scalar::Float(f) => serde_json::Number::from_f64(*f)
                .map_or_else(|| serde_json::Value::String(f.to_string()), Into::into),
            Scalar::Str(s) => serde_json::Value::String(s.clone()),
        }
    }
}

fn resolve_scalar(text: &str, plain: bool, tag: Option<&str>) -> Scalar {
    match tag {
        Some("str") => return Scalar::Str(text.to_string()),
        Some("null") => return Scalar::Null,
        _ => {}
    }
    if !plain {
        return Scalar::Str(text.to_string());
    }
    match text {
        "" | "~" | "null" | "Null" | "NULL" => return Scalar::Null,
        "true" | "True" | "TRUE" => return Scalar::Bool(true),
        "false" | "False" | "FALSE" => return Scalar::Bool(false),
        ".inf" | ".Inf" | ".INF" | "+.inf" | "+.Inf" | "+.INF" => {
            return Scalar::Float(f64::INFINITY);
        }
        "-.inf" | "-.Inf" | "-.INF" => return Scalar::Float(f64::NEG_INFINITY),
        ".nan" | ".NaN" | ".NAN" => return Scalar::Float(f64::NAN),
        _ => {}
    }
    if let Some(i) = parse_int(text) {
        return Scalar::Int(i);
    }
    if is_float(text)
        && let Ok(f) = text.parse::<f64>()
    {
        return Scalar::Float(f);
    }
    Scalar::Str(text.to_string())
}

fn parse_int(text: &str) -> Option<i64> {
    if let Some(hex) = text.strip_prefix("0x") {
        return i64::from_str_radix(hex, 16).ok();
    }
    if let Some(oct) = text.strip_prefix("0o") {
        return i64::from_str_radix(oct, 8).ok();
    }
    let digits = text.strip_prefix(['-', '+']).unwrap_or(text);
    if !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()) {
        text.parse().ok()
    } else {
        None
    }
}

/// `[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?`
fn is_float(text: &str) -> bool {
    let s = text.strip_prefix(['-', '+']).unwrap_or(text);
    let (mantissa, exponent) = match s.find(['e', 'E']) {
        Some(i) => (&s[..i], Some(&s[i + 1..])),
        None => (s, None),
    };
    let (int_part, frac_part) = match mantissa.find('.') {
        Some(i) => (&mantissa[..i], Some(&mantissa[i + 1..])),
        None => (mantissa, None),
    };
    let all_digits = |p: &str| p.bytes().all(|b| b.is_ascii_digit());
    let mantissa_ok = match frac_part {
        None => !int_part.is_empty() && all_digits(int_part),
        Some(frac) => {
            all_digits(int_part) && all_digits(frac) && (!int_part.is_empty() || !frac.is_empty())
        }
    };
    let exponent_ok = exponent.is_none_or(|e| {
        let e = e.strip_prefix(['-', '+']).unwrap_or(e);
        !e.is_empty() && all_digits(e)
    });
    mantissa_ok && exponent_ok
}

/// A YAML syntax or structure error at a position.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntaxError {
    pub mark: Mark,
    pub message: String,
}

/// How deep sequences and mappings may nest (a pipeline file needs about 6): a deeper tree
/// would overflow the stack when it is walked or dropped (found by the fuzz target `compose`).
pub const MAX_DEPTH: usize = 64;

/// Parse the first document of `text`. An empty document is an empty mapping.
pub fn parse(text: &str) -> Result<Node, SyntaxError> {
    let mut builder = Builder::default();
    let mut parser = Parser::new_from_str(text);
    // Event by event, not `Parser::load`: that one recurses once per nesting level (a deep file
    // overflowed the stack) and asserts on a missing document end.
    loop {
        let (event, marker) = parser.next_token().map_err(|e| SyntaxError {
            mark: Mark::from_marker(*e.marker()),
            message: e.info().to_string(),
        })?;
        let last = matches!(event, Event::DocumentEnd | Event::StreamEnd);
        builder.on_event(event, marker);
        if last || builder.error.is_some() {
            break;
        }
    }
    if let Some(error) = builder.error {
        return Err(error);
    }
    Ok(builder.root.unwrap_or(Node::Map {
        entries: Vec::new(),
        mark: Mark { line: 1, column: 1 },
    }))
}

enum Frame {
    Seq {
        items: Vec<Node>,
        mark: Mark,
        anchor: usize,
    },
    Map {
        entries: Vec<Entry>,
        merges: Vec<Node>,
        mark: Mark,
        anchor: usize,
        key: Option<(String, Mark)>,
    },
}

#[derive(Default)]
struct Builder {
    stack: Vec<Frame>,
    anchors: BTreeMap<usize, Node>,
    root: Option<Node>,
    error: Option<SyntaxError>,
}

impl Builder {
    fn fail(&mut self, mark: Mark, message: String) {
        if self.error.is_none() {
            self.error = Some(SyntaxError { mark, message });
        }
    }

    fn finish(&mut self, node: Node, anchor: usize) {
        if anchor != 0 {
            self.anchors.insert(anchor, node.clone());
        }
        self.push_value(node);
    }

    fn push_value(&mut self, node: Node) {
        let mut failure = None;
        match self.stack.last_mut() {
            None => {
                if self.root.is_none() {
                    self.root = Some(node);
                }
            }
            Some(Frame::Seq { items, .. }) => items.push(node),
            Some(Frame::Map {
                entries,
                merges,
                key,
                ..
            }) => match key.take() {
                None => match node {
                    Node::Scalar { text, mark, .. } => *key = Some((text, mark)),
                    other => {
                        failure = Some((
                            other.mark(),
                            "mapping keys must be scalars (complex keys are not supported)"
                                .to_string(),
                        ));
                    }
                },
                Some((k, key_mark)) => {
                    if k == "<<" {
                        merges.push(node);
                    } else if entries.iter().any(|e| e.key == k) {
                        failure = Some((key_mark, format!("duplicate key `{k}`")));
                    } else {
                        entries.push(Entry {
                            key: k,
                            key_mark,
                            value: node,
                        });
                    }
                }
            },
        }
        if let Some((mark, message)) = failure {
            self.fail(mark, message);
        }
    }

    fn end_map(&mut self, mut entries: Vec<Entry>, merges: Vec<Node>, mark: Mark, anchor: usize) {
        // Explicit keys win over merged ones; among merged maps the first wins (YAML merge key).
        for merge in merges {
            let sources = match merge {
                Node::Map { entries, .. } => vec![entries],
                Node::Seq { items, .. } => {
                    let mut maps = Vec::new();
                    for item in items {
                        match item {
                            Node::Map { entries, .. } => maps.push(entries),
                            other => {
                                self.fail(
                                    other.mark(),
                                    "a merge key `<<` takes a mapping or a list of mappings"
                                        .to_string(),
                                );
                                return;
                            }
                        }
                    }
                    maps
                }
                other => {
                    self.fail(
                        other.mark(),
                        "a merge key `<<` takes a mapping or a list of mappings".to_string(),
                    );
                    return;
                }
            };
            for source in sources {
                for entry in source {
                    if !entries.iter().any(|e| e.key == entry.key) {
                        entries.push(entry);
                    }
                }
            }
        }
        self.finish(Node::Map { entries, mark }, anchor);
    }
}

impl MarkedEventReceiver for Builder {
    fn on_event(&mut self, event: Event, marker: Marker) {
        if self.error.is_some() {
            return;
        }
        let mark = Mark::from_marker(marker);
        match event {
            Event::Scalar(text, style, anchor, tag) => {
                let tag = tag.and_then(|t| (t.handle == "!!").then_some(t.suffix));
                let node = Node::Scalar {
                    text,
                    plain: style == TScalarStyle::Plain,
                    tag,
                    mark,
                };
                self.finish(node, anchor);
            }
            Event::Alias(id) => match self.anchors.get(&id) {
                Some(node) => {
                    let node = node.clone();
                    self.push_value(node);
                }
                None => self.fail(mark, "alias to an unknown anchor".to_string()),
            },
            Event::SequenceStart(..) | Event::MappingStart(..) if self.stack.len() >= MAX_DEPTH => {
                self.fail(mark, format!("nested deeper than {MAX_DEPTH} levels"));
            }
            Event::SequenceStart(anchor, _) => self.stack.push(Frame::Seq {
                items: Vec::new(),
                mark,
                anchor,
            }),
            Event::MappingStart(anchor, _) => self.stack.push(Frame::Map {
                entries: Vec::new(),
                merges: Vec::new(),
                mark,
                anchor,
                key: None,
            }),
            Event::SequenceEnd => match self.stack.pop() {
                Some(Frame::Seq {
                    items,
                    mark,
                    anchor,
                }) => self.finish(Node::Seq { items, mark }, anchor),
                _ => self.fail(mark, "unbalanced sequence end".to_string()),
            },
            Event::MappingEnd => match self.stack.pop() {
                Some(Frame::Map {
                    entries,
                    merges,
                    mark,
                    anchor,
                    ..
                }) => self.end_map(entries, merges, mark, anchor),
                _ => self.fail(mark, "unbalanced mapping end".to_string()),
            },
            Event::Nothing
            | Event::StreamStart
            | Event::StreamEnd
            | Event::DocumentStart
            | Event::DocumentEnd => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map_entries(node: &Node) -> &[Entry] {
        match node {
            Node::Map { entries, .. } => entries,
            other => panic!("expected a map, got {other:?}"),
        }
    }

    #[test]
    fn a_tree_deeper_than_the_limit_is_an_error_not_a_stack_overflow() {
        let deep = "- ".repeat(30_000) + "x\n";
        let err = parse(&deep).unwrap_err();
        assert_eq!(
            err.message,
            format!("nested deeper than {MAX_DEPTH} levels")
        );
        let ok = "- ".repeat(MAX_DEPTH) + "x\n";
        assert!(parse(&ok).is_ok());
    }

    #[test]
    fn keys_remember_their_line_and_column() {
        let text = "version: \"0.5\"\nprocesses:\n  a:\n    command: echo hi\n";
        let root = parse(text).unwrap();
        let top = map_entries(&root);
        assert_eq!(top[0].key, "version");
        assert_eq!(top[0].key_mark, Mark { line: 1, column: 1 });
        assert_eq!(top[1].key, "processes");
        assert_eq!(top[1].key_mark.line, 2);
        let a = &map_entries(&top[1].value)[0];
        assert_eq!(
            (a.key.as_str(), a.key_mark),
            ("a", Mark { line: 3, column: 3 })
        );
        let command = &map_entries(&a.value)[0];
        assert_eq!(command.key_mark, Mark { line: 4, column: 5 });
        assert_eq!(
            command.value.mark(),
            Mark {
                line: 4,
                column: 14
            }
        );
        assert_eq!(command.value.resolve(), Scalar::Str("echo hi".into()));
    }

    #[test]
    fn core_schema_resolution() {
        let cases = [
            ("1", Scalar::Int(1)),
            ("-12", Scalar::Int(-12)),
            ("0x1f", Scalar::Int(31)),
            ("0o17", Scalar::Int(15)),
            ("0.5", Scalar::Float(0.5)),
            ("1e3", Scalar::Float(1000.0)),
            (".5", Scalar::Float(0.5)),
            ("true", Scalar::Bool(true)),
            ("False", Scalar::Bool(false)),
            ("~", Scalar::Null),
            ("", Scalar::Null),
            ("1.2.3", Scalar::Str("1.2.3".into())),
            ("e3", Scalar::Str("e3".into())),
            ("yes", Scalar::Str("yes".into())),
            ("-", Scalar::Str("-".into())),
            (".", Scalar::Str(".".into())),
        ];
        for (text, expected) in cases {
            assert_eq!(resolve_scalar(text, true, None), expected, "{text:?}");
        }
        assert_eq!(resolve_scalar("1", false, None), Scalar::Str("1".into()));
        assert_eq!(
            resolve_scalar("1", true, Some("str")),
            Scalar::Str("1".into())
        );
    }

    #[test]
    fn anchors_aliases_and_merge_keys() {
        let text = "base: &b\n  x: 1\n  y: 2\nother:\n  <<: *b\n  y: 3\nlist: [*b]\n";
        let json = parse(text).unwrap().to_json();
        assert_eq!(json["other"], serde_json::json!({"y": 3, "x": 1}));
        assert_eq!(json["list"], serde_json::json!([{"x": 1, "y": 2}]));
    }

    #[test]
    fn duplicate_keys_are_an_error_with_their_line() {
        let error = parse("a: 1\nb: 2\na: 3\n").unwrap_err();
        assert_eq!(error.mark.line, 3);
        assert!(error.message.contains("duplicate key `a`"), "{error:?}");
    }

    #[test]
    fn syntax_errors_have_a_line() {
        let error = parse("a:\n  b: [1, 2\nc: 3\n").unwrap_err();
        assert!(error.mark.line >= 2, "{error:?}");
    }

    #[test]
    fn empty_document_is_an_empty_map() {
        assert_eq!(parse("").unwrap().to_json(), serde_json::json!({}));
        assert_eq!(
            parse("# only a comment\n").unwrap().to_json(),
            serde_json::json!({})
        );
    }
}

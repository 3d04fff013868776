//! `${VAR}` and `${VAR:-default}` in commands, from a map the caller passes.
//!
//! Why a map and not the environment: what a run depends on must be visible at the call site
//! (the binary directory, the config directory, the iceoryx2 domain, the output directory), not
//! hidden in whatever shell started `frsba up`. The caller may of course fill the map from the
//! environment. Rules:
//! - `${NAME}`: the value of `NAME`; an unset name is an error (process-compose would put an
//!   empty string there, which turns `${FRSBA_BIN_DIR}/frsba-sensor` into `/frsba-sensor`);
//! - `${NAME:-default}`: the value, or `default` when `NAME` is unset or empty;
//! - `$$`: a literal `$` (process-compose's escape);
//! - `$NAME` without braces, and any other `$`, is left as written: in a `command` the shell
//!   expands it from the child's environment.

use std::collections::BTreeMap;

/// Variables for substitution: name → value.
pub type Vars = BTreeMap<String, String>;

/// Why a text could not be substituted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SubstError {
    #[error("variable `{name}` is not set and has no default (write `${{{name}:-default}}`)")]
    Unset { name: String },
    #[error("unterminated `${{` at byte {offset}")]
    Unterminated { offset: usize },
    #[error("`${{{inner}}}` is not supported: use `${{NAME}}` or `${{NAME:-default}}`")]
    Unsupported { inner: String },
}

/// Replace every `${NAME}` and `${NAME:-default}` in `text`.
pub fn substitute(text: &str, vars: &Vars) -> Result<String, SubstError> {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    let mut offset = 0;
    while let Some(i) = rest.find('$') {
        out.push_str(&rest[..i]);
        let after = &rest[i + 1..];
        if let Some(tail) = after.strip_prefix('$') {
            out.push('$');
            offset += i + 2;
            rest = tail;
        } else if let Some(body) = after.strip_prefix('{') {
            let Some(end) = body.find('}') else {
                return Err(SubstError::Unterminated { offset: offset + i });
            };
            let inner = &body[..end];
            out.push_str(&expand(inner, vars)?);
            offset += i + 2 + end + 1;
            rest = &body[end + 1..];
        } else {
            out.push('$');
            offset += i + 1;
            rest = after;
        }
    }
    out.push_str(rest);
    Ok(out)
}

fn expand(inner: &str, vars: &Vars) -> Result<String, SubstError> {
    let (name, default) = match inner.find(":-") {
        Some(i) => (&inner[..i], Some(&inner[i + 2..])),
        None => (inner, None),
    };
    if !is_name(name) {
        return Err(SubstError::Unsupported {
            inner: inner.to_string(),
        });
    }
    match (vars.get(name), default) {
        (Some(value), Some(default)) if value.is_empty() => Ok(default.to_string()),
        (Some(value), _) => Ok(value.clone()),
        (None, Some(default)) => Ok(default.to_string()),
        (None, None) => Err(SubstError::Unset {
            name: name.to_string(),
        }),
    }
}

/// `[A-Za-z_][A-Za-z0-9_]*`
pub(crate) fn is_name(name: &str) -> bool {
    let mut chars = name.chars();
    chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vars(pairs: &[(&str, &str)]) -> Vars {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    }

    #[test]
    fn braces_and_defaults() {
        let v = vars(&[("BIN", "/opt/bin"), ("EMPTY", "")]);
        assert_eq!(substitute("${BIN}/x", &v).unwrap(), "/opt/bin/x");
        assert_eq!(substitute("${BIN:-target}/x", &v).unwrap(), "/opt/bin/x");
        assert_eq!(
            substitute("${NOPE:-target/release}/x", &v).unwrap(),
            "target/release/x"
        );
        assert_eq!(substitute("${EMPTY:-d}", &v).unwrap(), "d");
        assert_eq!(substitute("${EMPTY}", &v).unwrap(), "");
        assert_eq!(substitute("${NOPE:-}", &v).unwrap(), "");
        assert_eq!(
            substitute("a ${BIN} b ${X:-1} c ${BIN}", &v).unwrap(),
            "a /opt/bin b 1 c /opt/bin"
        );
    }

    #[test]
    fn the_pipeline_command_expands() {
        let command = "${FRSBA_BIN_DIR:-target/release}/frsba-sensor --config ${FRSBA_CONFIG:-config} --domain ${FRSBA_DOMAIN:-frsba}";
        assert_eq!(
            substitute(command, &Vars::new()).unwrap(),
            "target/release/frsba-sensor --config config --domain frsba"
        );
        let v = vars(&[("FRSBA_BIN_DIR", "/b"), ("FRSBA_DOMAIN", "t42")]);
        assert_eq!(
            substitute(command, &v).unwrap(),
            "/b/frsba-sensor --config config --domain t42"
        );
    }

    #[test]
    fn dollars_left_for_the_shell() {
        let v = Vars::new();
        assert_eq!(
            substitute("echo $HOME $1 $", &v).unwrap(),
            "echo $HOME $1 $"
        );
        assert_eq!(substitute("cost $$5 $${X}", &v).unwrap(), "cost $5 ${X}");
    }

    #[test]
    fn errors_name_the_problem() {
        let v = Vars::new();
        assert_eq!(
            substitute("x ${MISSING} y", &v),
            Err(SubstError::Unset {
                name: "MISSING".into()
            })
        );
        assert_eq!(
            substitute("ab ${OPEN", &v),
            Err(SubstError::Unterminated { offset: 3 })
        );
        assert_eq!(
            substitute("${A-b}", &v),
            Err(SubstError::Unsupported {
                inner: "A-b".into()
            })
        );
        assert!(matches!(
            substitute("${}", &v),
            Err(SubstError::Unsupported { .. })
        ));
        let message = SubstError::Unset { name: "X".into() }.to_string();
        assert_eq!(
            message,
            "variable `X` is not set and has no default (write `${X:-default}`)"
        );
    }

    #[test]
    fn unterminated_offset_counts_earlier_expansions() {
        let v = vars(&[("A", "long value")]);
        assert_eq!(
            substitute("${A} ${B", &v),
            Err(SubstError::Unterminated { offset: 5 })
        );
    }

    #[test]
    fn names() {
        assert!(is_name("FRSBA_BIN_DIR"));
        assert!(is_name("_x1"));
        assert!(!is_name("1x"));
        assert!(!is_name(""));
        assert!(!is_name("A-B"));
    }
}

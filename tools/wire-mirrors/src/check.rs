//! `--check`: the committed mirrors against what the Rust types give, item by item, so a drift
//! is reported by the type and the field it is in rather than by a line number.

/// One difference.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Drift {
    /// The class (or `module` for text outside every class).
    pub item: String,
    /// The field, `type_name()`, or `None` for the item's other lines.
    pub field: Option<String>,
    pub what: String,
}

impl std::fmt::Display for Drift {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.field {
            Some(field) => write!(f, "{}.{field}: {}", self.item, self.what),
            None => write!(f, "{}: {}", self.item, self.what),
        }
    }
}

/// A section of the Python text: a top-level class or function, or the module's own lines.
#[derive(Debug)]
struct Section<'a> {
    name: String,
    /// Keyed lines (fields, `type_name()`), in order.
    keyed: Vec<(String, &'a str)>,
    /// Every other line, in order.
    other: Vec<&'a str>,
}

fn sections(text: &str) -> Vec<Section<'_>> {
    let mut out = vec![Section {
        name: "module".into(),
        keyed: Vec::new(),
        other: Vec::new(),
    }];
    let mut in_type_name = false;
    for line in text.lines() {
        let top = line
            .strip_prefix("class ")
            .or_else(|| line.strip_prefix("def "));
        if let Some(rest) = top {
            let name: String = rest
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            out.push(Section {
                name,
                keyed: Vec::new(),
                other: Vec::new(),
            });
            in_type_name = false;
            continue;
        }
        let Some(current) = out.last_mut() else {
            continue;
        };
        if let Some(rest) = line.strip_prefix("        (\"") {
            let field: String = rest.chars().take_while(|c| *c != '"').collect();
            current.keyed.push((field, line));
        } else if line.trim_start().starts_with("def type_name(") {
            in_type_name = true;
        } else if in_type_name && line.trim_start().starts_with("return ") {
            current.keyed.push(("type_name()".into(), line));
            in_type_name = false;
        } else if !line.trim().is_empty() {
            current.other.push(line);
        }
    }
    out
}

/// "committed `a`, Rust gives `b`", with the whole lines quoted when they differ only in
/// their spaces.
fn differ(old: &str, new: &str) -> String {
    if old.trim() == new.trim() {
        format!("committed {old:?}, Rust gives {new:?} (spacing)")
    } else {
        format!("committed `{}`, Rust gives `{}`", old.trim(), new.trim())
    }
}

/// Every difference of `committed` from `expected`, by type and field. Empty when equal.
pub fn compare(expected: &str, committed: &str) -> Vec<Drift> {
    if expected == committed {
        return Vec::new();
    }
    let want = sections(expected);
    let have = sections(committed);
    let mut drifts = Vec::new();
    for w in &want {
        let Some(h) = have.iter().find(|h| h.name == w.name) else {
            drifts.push(Drift {
                item: w.name.clone(),
                field: None,
                what: "missing from the committed file (a Rust type added or renamed?)".into(),
            });
            continue;
        };
        for (field, line) in &w.keyed {
            match h.keyed.iter().find(|(f, _)| f == field) {
                None => drifts.push(Drift {
                    item: w.name.clone(),
                    field: Some(field.clone()),
                    what: format!(
                        "missing from the committed file; Rust gives `{}`",
                        line.trim()
                    ),
                }),
                Some((_, old)) if old != line => drifts.push(Drift {
                    item: w.name.clone(),
                    field: Some(field.clone()),
                    what: differ(old, line),
                }),
                Some(_) => {}
            }
        }
        for (field, line) in &h.keyed {
            if !w.keyed.iter().any(|(f, _)| f == field) {
                drifts.push(Drift {
                    item: w.name.clone(),
                    field: Some(field.clone()),
                    what: format!("committed `{}`, not in the Rust type", line.trim()),
                });
            }
        }
        let order = |s: &Section<'_>| s.keyed.iter().map(|(f, _)| f.clone()).collect::<Vec<_>>();
        if drifts.is_empty() && order(w) != order(h) {
            drifts.push(Drift {
                item: w.name.clone(),
                field: None,
                what: format!(
                    "fields in another order: committed {:?}, Rust {:?}",
                    order(h),
                    order(w)
                ),
            });
        }
        if w.other != h.other {
            let i = w
                .other
                .iter()
                .zip(&h.other)
                .position(|(a, b)| a != b)
                .unwrap_or(w.other.len().min(h.other.len()));
            drifts.push(Drift {
                item: w.name.clone(),
                field: None,
                what: differ(
                    h.other.get(i).copied().unwrap_or("(nothing)"),
                    w.other.get(i).copied().unwrap_or("(nothing)"),
                ),
            });
        }
    }
    for h in &have {
        if !want.iter().any(|w| w.name == h.name) {
            drifts.push(Drift {
                item: h.name.clone(),
                field: None,
                what: "in the committed file, but no such Rust item (renamed or removed?)".into(),
            });
        }
    }
    if drifts.is_empty() {
        // Same items, same lines: only blank lines or the order of the items differ.
        drifts.push(Drift {
            item: "module".into(),
            field: None,
            what: "the items or blank lines are in another order".into(),
        });
    }
    drifts
}

#[cfg(test)]
mod tests {
    use super::*;

    fn generated() -> String {
        crate::generate().expect("the mirrors render").wire_py
    }

    #[test]
    fn equal_texts_have_no_drift() {
        let g = generated();
        assert_eq!(compare(&g, &g), Vec::new());
    }

    #[test]
    fn a_moved_or_resized_field_is_named_with_its_type() {
        let g = generated();
        // CoilSample's applied_duty at another offset (a field moved in Rust).
        let moved = g.replace(
            "(\"applied_duty\", ctypes.c_double * 2),  # offset 216",
            "(\"applied_duty\", ctypes.c_double * 2),  # offset 224",
        );
        assert!(moved != g, "the pattern matched nothing");
        let d = compare(&g, &moved);
        assert_eq!(d.len(), 1, "{d:?}");
        assert_eq!(
            (d[0].item.as_str(), d[0].field.as_deref()),
            ("CoilSample", Some("applied_duty"))
        );
        // CommandSample's s1 resized to f32.
        let resized = g.replace(
            "(\"s1\", ctypes.c_double),  # offset 80, 8 bytes",
            "(\"s1\", ctypes.c_float),  # offset 80, 4 bytes",
        );
        assert!(resized != g, "the pattern matched nothing");
        let d = compare(&g, &resized);
        assert_eq!(d.len(), 1, "{d:?}");
        assert!(
            d[0].to_string().starts_with("CommandSample.s1: committed"),
            "{}",
            d[0]
        );
    }

    #[test]
    fn a_renamed_type_and_a_changed_type_name_are_named() {
        let g = generated();
        let renamed = g.replace("class StopSample(", "class EmergencyStop(");
        let d = compare(&g, &renamed);
        let items: Vec<&str> = d.iter().map(|x| x.item.as_str()).collect();
        assert!(
            items.contains(&"StopSample") && items.contains(&"EmergencyStop"),
            "{d:?}"
        );
        let retyped = g.replace("return \"frsba::FitSample\"", "return \"frsba::Fit\"");
        let d = compare(&g, &retyped);
        assert_eq!(d.len(), 1, "{d:?}");
        assert_eq!(
            (d[0].item.as_str(), d[0].field.as_deref()),
            ("FitSample", Some("type_name()"))
        );
    }

    #[test]
    fn a_dropped_field_and_a_changed_constant_are_named() {
        let g = generated();
        let dropped: String = g
            .lines()
            .filter(|l| !l.contains("(\"deadline_misses\""))
            .map(|l| format!("{l}\n"))
            .collect();
        let d = compare(&g, &dropped);
        assert_eq!(
            (d[0].item.as_str(), d[0].field.as_deref()),
            ("TruthSample", Some("deadline_misses"))
        );
        let changed = g.replace("SUBSCRIBER_BUFFER = 4096", "SUBSCRIBER_BUFFER = 1024");
        assert!(changed != g, "the pattern matched nothing");
        let d = compare(&g, &changed);
        assert_eq!(d[0].item, "module");
        assert!(d[0].what.contains("SUBSCRIBER_BUFFER = 4096"), "{}", d[0]);
    }
}

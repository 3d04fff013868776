//! Start order: dependencies first, ties broken by name, so every run starts (and stops, in
//! reverse) in the same order.

use std::collections::{BTreeMap, BTreeSet};

/// A dependency cycle, written as the path that closes it: `[a, b, a]`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("dependency cycle: {}", .0.join(" -> "))]
pub struct Cycle(pub Vec<String>);

/// Order `deps` (process → the processes it depends on) so that every process comes after its
/// dependencies; among processes that could go next, the smallest name goes first (Kahn's
/// algorithm with an ordered ready set). Dependencies on names that are not keys are ignored
/// (the caller checks that they exist).
pub fn start_order(deps: &BTreeMap<String, Vec<String>>) -> Result<Vec<String>, Cycle> {
    let mut waiting_on: BTreeMap<&str, BTreeSet<&str>> = deps
        .iter()
        .map(|(name, on)| {
            let on = on
                .iter()
                .map(String::as_str)
                .filter(|d| deps.contains_key(*d))
                .collect();
            (name.as_str(), on)
        })
        .collect();
    let mut order = Vec::with_capacity(deps.len());
    let mut ready: BTreeSet<&str> = waiting_on
        .iter()
        .filter(|(_, on)| on.is_empty())
        .map(|(name, _)| *name)
        .collect();
    while let Some(next) = ready.pop_first() {
        waiting_on.remove(next);
        order.push(next.to_string());
        for (name, on) in &mut waiting_on {
            if on.remove(next) && on.is_empty() {
                ready.insert(name);
            }
        }
    }
    if waiting_on.is_empty() {
        Ok(order)
    } else {
        Err(find_cycle(&waiting_on))
    }
}

/// Every process left in `waiting_on` waits on another one left there, so walking from the
/// smallest name along the smallest unmet dependency must come back to a process already seen.
fn find_cycle(waiting_on: &BTreeMap<&str, BTreeSet<&str>>) -> Cycle {
    let mut path: Vec<&str> = Vec::new();
    let mut current = waiting_on.keys().next().copied();
    while let Some(name) = current {
        if let Some(start) = path.iter().position(|p| *p == name) {
            let mut cycle: Vec<String> = path[start..].iter().map(|s| s.to_string()).collect();
            cycle.push(name.to_string());
            return Cycle(cycle);
        }
        path.push(name);
        current = waiting_on
            .get(name)
            .and_then(|on| on.iter().find(|d| waiting_on.contains_key(**d)))
            .copied();
    }
    Cycle(path.iter().map(|s| s.to_string()).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn graph(edges: &[(&str, &[&str])]) -> BTreeMap<String, Vec<String>> {
        edges
            .iter()
            .map(|(n, on)| (n.to_string(), on.iter().map(|s| s.to_string()).collect()))
            .collect()
    }

    #[test]
    fn the_pipeline_order() {
        let g = graph(&[
            ("plant-sim", &[]),
            ("sensor", &["plant-sim"]),
            ("valve-driver", &["plant-sim"]),
            ("controller", &["sensor", "valve-driver"]),
            ("ident", &["controller"]),
        ]);
        assert_eq!(
            start_order(&g).unwrap(),
            ["plant-sim", "sensor", "valve-driver", "controller", "ident"]
        );
    }

    #[test]
    fn ties_go_by_name_and_dependencies_come_first() {
        let g = graph(&[("c", &[]), ("a", &["d"]), ("b", &[]), ("d", &[])]);
        // ready at first: b, c, d → b; then c; then d, which frees a (a < d was not ready).
        assert_eq!(start_order(&g).unwrap(), ["b", "c", "d", "a"]);
    }

    #[test]
    fn a_freed_process_with_a_smaller_name_goes_before_larger_ready_ones() {
        let g = graph(&[("z", &[]), ("y", &[]), ("a", &["y"])]);
        assert_eq!(start_order(&g).unwrap(), ["y", "a", "z"]);
    }

    #[test]
    fn cycles_are_named() {
        let g = graph(&[("a", &["b"]), ("b", &["c"]), ("c", &["a"]), ("d", &[])]);
        assert_eq!(
            start_order(&g),
            Err(Cycle(vec!["a".into(), "b".into(), "c".into(), "a".into()]))
        );
        let g = graph(&[("x", &["x"])]);
        assert_eq!(
            start_order(&g).unwrap_err().to_string(),
            "dependency cycle: x -> x"
        );
    }

    #[test]
    fn a_cycle_behind_a_waiting_process_is_found() {
        // e waits on the cycle b <-> c but is not part of it.
        let g = graph(&[("e", &["b"]), ("b", &["c"]), ("c", &["b"])]);
        assert_eq!(
            start_order(&g),
            Err(Cycle(vec!["b".into(), "c".into(), "b".into()]))
        );
    }
}

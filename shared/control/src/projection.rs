//! Discontinuous projection of the adaptation law (SPEC §7.1, Eqs. 12–13).
//!
//! The ARC proof needs γ̂ ∈ Ωγ at all times (property P1): the robust terms are sized by the width
//! of Ωγ, and γ̂3, γ̂4 divide. [`proj`] is Eq. 12 on a rate; [`project`] is the discrete update
//! γ̂(k+1) = clamp(γ̂(k) + step, γmin, γmax) the controller actually runs. Both are pure and
//! componentwise; a component at a bound keeps only an inward step.

/// Eq. 12: the rate `rate` with its outward components zeroed where γ̂ sits on a bound.
pub fn proj(gamma_hat: &[f64; 5], rate: &[f64; 5], min: &[f64; 5], max: &[f64; 5]) -> [f64; 5] {
    let mut out = *rate;
    for j in 0..5 {
        if (gamma_hat[j] >= max[j] && rate[j] > 0.0) || (gamma_hat[j] <= min[j] && rate[j] < 0.0) {
            out[j] = 0.0;
        }
    }
    out
}

/// The discrete projected update: `clamp(gamma_hat + step, min, max)` componentwise. A
/// non-finite step component leaves that component unchanged (a fault must not corrupt γ̂).
pub fn project(gamma_hat: &[f64; 5], step: &[f64; 5], min: &[f64; 5], max: &[f64; 5]) -> [f64; 5] {
    let mut out = *gamma_hat;
    for j in 0..5 {
        let candidate = gamma_hat[j] + step[j];
        if candidate.is_finite() {
            out[j] = candidate.clamp(min[j], max[j]);
        }
        // Keep the invariant even if the caller handed in an estimate outside the set.
        out[j] = out[j].clamp(min[j], max[j]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const MIN: [f64; 5] = [280.0, 19.6, 252.0, 8.4e5, 4.2e4];
    const MAX: [f64; 5] = [520.0, 36.4, 468.0, 1.96e6, 5.9e5];

    fn within() -> impl Strategy<Value = [f64; 5]> {
        (
            0.0..=1.0f64,
            0.0..=1.0f64,
            0.0..=1.0f64,
            0.0..=1.0f64,
            0.0..=1.0f64,
        )
            .prop_map(|t| {
                let s = [t.0, t.1, t.2, t.3, t.4];
                let mut g = [0.0; 5];
                for j in 0..5 {
                    g[j] = MIN[j] + s[j] * (MAX[j] - MIN[j]);
                }
                g
            })
    }

    fn any_step() -> impl Strategy<Value = [f64; 5]> {
        let one = prop_oneof![
            -1e12..1e12f64,
            -10.0..10.0f64,
            Just(f64::MAX),
            Just(-f64::MAX),
            Just(0.0)
        ];
        [one.clone(), one.clone(), one.clone(), one.clone(), one]
    }

    #[test]
    fn hand_cases() {
        let g = [280.0, 30.0, 468.0, 1e6, 1e5];
        let step = [-5.0, 1.0, 5.0, -2e6, 1.0];
        let next = project(&g, &step, &MIN, &MAX);
        assert_eq!(next, [280.0, 31.0, 468.0, 8.4e5, 100_001.0]);
        let rate = proj(&g, &step, &MIN, &MAX);
        // At γ1 = min an inward (positive) rate would pass, the outward −5 is zeroed; at γ3 = max
        // the outward +5 is zeroed; interior components pass unchanged (even a huge one).
        assert_eq!(rate, [0.0, 1.0, 0.0, -2e6, 1.0]);
        let inward = proj(&g, &[5.0, 0.0, -5.0, 0.0, 0.0], &MIN, &MAX);
        assert_eq!(inward, [5.0, 0.0, -5.0, 0.0, 0.0]);
    }

    #[test]
    fn non_finite_step_leaves_the_component() {
        let g = [300.0, 30.0, 300.0, 1e6, 1e5];
        let next = project(&g, &[f64::NAN, f64::INFINITY, 1.0, 0.0, 0.0], &MIN, &MAX);
        assert_eq!(next, [300.0, 30.0, 301.0, 1e6, 1e5]);
    }

    proptest! {
        #[test]
        fn update_stays_in_bounds(g in within(), step in any_step()) {
            let next = project(&g, &step, &MIN, &MAX);
            for j in 0..5 {
                prop_assert!(next[j] >= MIN[j] && next[j] <= MAX[j], "{j}: {}", next[j]);
            }
        }

        #[test]
        fn repeated_updates_stay_in_bounds(g0 in within(), steps in proptest::collection::vec(any_step(), 1..30)) {
            let mut g = g0;
            for s in &steps {
                g = project(&g, s, &MIN, &MAX);
                for j in 0..5 {
                    prop_assert!(g[j] >= MIN[j] && g[j] <= MAX[j]);
                }
            }
        }

        #[test]
        fn proj_zeroes_only_outward_components_at_a_bound(
            g in within(),
            at in proptest::collection::vec(0u8..3, 5),
            rate in any_step(),
        ) {
            // Put some components on their lower (1) or upper (2) bound.
            let mut g = g;
            for j in 0..5 {
                match at[j] {
                    1 => g[j] = MIN[j],
                    2 => g[j] = MAX[j],
                    _ => {}
                }
            }
            let p = proj(&g, &rate, &MIN, &MAX);
            for j in 0..5 {
                let outward = (g[j] == MAX[j] && rate[j] > 0.0) || (g[j] == MIN[j] && rate[j] < 0.0);
                if outward {
                    prop_assert_eq!(p[j], 0.0);
                } else {
                    prop_assert_eq!(p[j], rate[j]);
                }
            }
            // The discrete update at a bound: an outward step leaves the component on the bound,
            // an inward step moves it (clamped at the opposite bound).
            let next = project(&g, &rate, &MIN, &MAX);
            for j in 0..5 {
                if (g[j] == MAX[j] && rate[j] > 0.0) || (g[j] == MIN[j] && rate[j] < 0.0) {
                    prop_assert_eq!(next[j], g[j]);
                } else if rate[j].is_finite() && rate[j] != 0.0 {
                    let expected = (g[j] + rate[j]).clamp(MIN[j], MAX[j]);
                    prop_assert_eq!(next[j], expected);
                }
            }
        }
    }
}

//! Identification tests on synthetic data from an independent exact simulation of the truth.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::*;

pub(crate) const TS: f64 = 0.005;
/// SPEC §5's check case: (a1, a0, b0) = (28, 400, 360), here with an offset of 1.5°.
pub(crate) const TRUTH: [f64; 4] = [28.0, 400.0, 360.0, 1.5];

/// Exact response of θ = b0/(s² + a1 s + a0)·u + d from equilibrium to the sampled input
/// `u` moving between samples as `hold` says, computed from the closed-form transition matrix
/// of an underdamped pair (no matrix exponential, so it checks the crate's discretization
/// rather than repeating it): Φ = e^{AT}, Γ0 = A⁻¹(Φ − I)B and, for the linear ramp,
/// Γ1 = Γ0 − A⁻¹ΦB + A⁻²(Φ − I)B/T.
pub(crate) fn simulate_truth_with(p: [f64; 4], u: &[f64], hold: SignalHold) -> Vec<f64> {
    let [a1, a0, b0, d] = p;
    let sigma = a1 / 2.0;
    let w = (a0 - sigma * sigma).sqrt();
    let (s, c) = (w * TS).sin_cos();
    let e = (-sigma * TS).exp();
    let phi = [
        [e * (c + sigma * s / w), e * s / w],
        [-e * a0 * s / w, e * (c - sigma * s / w)],
    ];
    // A⁻¹ = [[−a1/a0, −1/a0], [1, 0]].
    let ainv = |v: [f64; 2]| [(-a1 * v[0] - v[1]) / a0, v[0]];
    let gamma0 = ainv([b0 * phi[0][1], b0 * (phi[1][1] - 1.0)]);
    let gamma1 = match hold {
        SignalHold::Zoh => [0.0, 0.0],
        SignalHold::Foh => {
            let w1 = ainv([b0 * phi[0][1], b0 * phi[1][1]]);
            let w2 = ainv(gamma0);
            [
                gamma0[0] - w1[0] + w2[0] / TS,
                gamma0[1] - w1[1] + w2[1] / TS,
            ]
        }
    };
    let mut x = [b0 / a0 * u[0], 0.0];
    u.iter()
        .enumerate()
        .map(|(k, &uk)| {
            let y = x[0] + d;
            let du = u.get(k + 1).map_or(0.0, |&next| next - uk);
            x = [
                phi[0][0] * x[0] + phi[0][1] * x[1] + gamma0[0] * uk + gamma1[0] * du,
                phi[1][0] * x[0] + phi[1][1] * x[1] + gamma0[1] * uk + gamma1[1] * du,
            ];
            y
        })
        .collect()
}

/// [`simulate_truth_with`] for a piecewise-linear input (FOH), the crate's default hold.
pub(crate) fn simulate_truth(p: [f64; 4], u: &[f64]) -> Vec<f64> {
    simulate_truth_with(p, u, SignalHold::Foh)
}

/// Multi-sine of `lines` consecutive harmonics of f0 = 0.05 Hz with Schroeder phases, as a
/// function of continuous time (s), scaled so that its samples every TS over `duration_s`
/// span [lo, hi] kPa (between samples it may stray outside by a hair).
pub(crate) fn multisine_fn(
    lines: usize,
    duration_s: f64,
    lo: f64,
    hi: f64,
) -> impl Fn(f64) -> f64 + Copy {
    let n = (duration_s / TS).round() as usize;
    let f0 = 0.05;
    let raw = move |t: f64| -> f64 {
        (1..=lines)
            .map(|k| {
                let kf = k as f64;
                let phase = -std::f64::consts::PI * kf * (kf - 1.0) / lines as f64;
                (2.0 * std::f64::consts::PI * kf * f0 * t + phase).sin()
            })
            .sum()
    };
    let (mn, mx) = (0..n)
        .map(|i| raw(i as f64 * TS))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    move |t| lo + (hi - lo) * (raw(t) - mn) / (mx - mn)
}

/// [`multisine_fn`] sampled every TS over `duration_s`.
pub(crate) fn multisine(lines: usize, duration_s: f64, lo: f64, hi: f64) -> Vec<f64> {
    let n = (duration_s / TS).round() as usize;
    let f = multisine_fn(lines, duration_s, lo, hi);
    (0..n).map(|i| f(i as f64 * TS)).collect()
}

/// The true continuous system driven by the continuous input `u_of_t` (kPa, t in s),
/// integrated by RK4 at TS/`substeps` from the equilibrium for u(0), sampled every TS for `n`
/// samples: what a simulator whose pressure is a continuous signal records.
fn simulate_truth_continuous(
    p: [f64; 4],
    u_of_t: impl Fn(f64) -> f64,
    n: usize,
    substeps: u32,
) -> (Vec<f64>, Vec<f64>) {
    let [a1, a0, b0, d] = p;
    let f = |x: [f64; 2], u: f64| [x[1], -a0 * x[0] - a1 * x[1] + b0 * u];
    let h = TS / f64::from(substeps);
    let mut x = [b0 / a0 * u_of_t(0.0), 0.0];
    let (mut us, mut ys) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for k in 0..n {
        let t0 = k as f64 * TS;
        let mut u_start = u_of_t(t0);
        us.push(u_start);
        ys.push(x[0] + d);
        for i in 0..substeps {
            let t = t0 + f64::from(i) * h;
            let u_mid = u_of_t(t + 0.5 * h);
            let u_end = u_of_t(t + h);
            let k1 = f(x, u_start);
            let k2 = f([x[0] + 0.5 * h * k1[0], x[1] + 0.5 * h * k1[1]], u_mid);
            let k3 = f([x[0] + 0.5 * h * k2[0], x[1] + 0.5 * h * k2[1]], u_mid);
            let k4 = f([x[0] + h * k3[0], x[1] + h * k3[1]], u_end);
            for j in 0..2 {
                x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
            }
            u_start = u_end;
        }
    }
    (us, ys)
}

/// Measured records: the true system driven by `u`, noise of σ_y on y and σ_u on u.
fn noisy_record(u: &[f64], sigma_y: f64, sigma_u: f64, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let y = simulate_truth(TRUTH, u);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let ny = Normal::new(0.0, sigma_y).unwrap();
    let nu = Normal::new(0.0, sigma_u).unwrap();
    let um = u.iter().map(|v| v + nu.sample(&mut rng)).collect();
    let ym = y.iter().map(|v| v + ny.sample(&mut rng)).collect();
    (um, ym)
}

fn rel_err(m: &TfModel) -> [f64; 4] {
    let p = m.as_array();
    [0, 1, 2, 3].map(|i| (p[i] - TRUTH[i]).abs() / TRUTH[i].abs())
}

fn max_rel3(m: &TfModel) -> f64 {
    let e = rel_err(m);
    e[0].max(e[1]).max(e[2])
}

#[test]
fn independent_truth_simulation_matches_tf_model() {
    let u = multisine(20, 20.0, 20.0, 90.0);
    let model = TfModel::from_array(TRUTH);
    for hold in [SignalHold::Zoh, SignalHold::Foh] {
        let a = simulate_truth_with(TRUTH, &u, hold);
        let b = model.simulate_with(&u, TS, hold);
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-10, "{hold:?}: {x} vs {y}");
        }
    }
    // `simulate` is the FOH simulation.
    assert_eq!(
        model.simulate(&u, TS),
        model.simulate_with(&u, TS, SignalHold::Foh)
    );
}

/// The RK4 generator of the continuous-input tests, checked on a case with a closed form:
/// a piecewise-linear input gives the exact FOH response.
#[test]
fn continuous_generator_matches_closed_form_on_a_ramp_input() {
    let samples = multisine(20, 20.0, 20.0, 90.0);
    let u_of_t = |t: f64| {
        let k = ((t / TS).floor() as usize).min(samples.len() - 2);
        let tau = (t - k as f64 * TS) / TS;
        samples[k] + (samples[k + 1] - samples[k]) * tau
    };
    let (us, ys) = simulate_truth_continuous(TRUTH, u_of_t, samples.len() - 1, 100);
    let exact = simulate_truth(TRUTH, &samples);
    let worst = ys
        .iter()
        .zip(&exact)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "{worst}");
    for (a, b) in us.iter().zip(&samples) {
        assert!((a - b).abs() < 1e-9);
    }
}

/// Piecewise-linear input, the default FOH input hold: the truth to machine precision.
#[test]
fn noise_free_output_error_recovers_truth() {
    let u = multisine(20, 60.0, 20.0, 90.0);
    let y = simulate_truth(TRUTH, &u);
    let id = identify(&u, &y, TS, &SrivcOptions::default()).unwrap();
    println!(
        "noise-free: SVF {:?}\n SRIVC {:?} ({} it)\n OE {:?} ({} steps)",
        id.svf_start, id.srivc, id.srivc_iterations, id.model, id.refine_iterations
    );
    let e = rel_err(&id.model);
    assert!(e.iter().all(|&x| x < 1e-6), "{e:?} {:?}", id.model);
    assert_eq!(id.method, Method::OutputError);
    assert!(id.converged);
    assert!(id.fit_pct > 99.999, "{}", id.fit_pct);
    assert!(id.residual_rms < 1e-6);
    assert_eq!(id.samples_used, 12_000 - 400);
    // The start stages are close too.
    assert!(max_rel3(&id.svf_start) < 0.01, "SVF {:?}", id.svf_start);
    assert!(max_rel3(&id.srivc) < 0.01, "SRIVC {:?}", id.srivc);
    assert_eq!(id.srivc_stop, SrivcStop::Converged);
    assert!(id.srivc_iterations <= 10, "{}", id.srivc_iterations);
    assert_eq!(id.input_hold, SignalHold::Foh);
    assert_eq!(id.simulate(&u, TS), id.model.simulate(&u, TS));
}

/// Piecewise-constant input, the ZOH input hold: the truth to machine precision as well; and
/// each hold's data with the other hold is measurably off (so the holds really matter).
#[test]
fn noise_free_zoh_data_with_zoh_hold_recovers_truth() {
    let u = multisine(20, 60.0, 20.0, 90.0);
    let y = simulate_truth_with(TRUTH, &u, SignalHold::Zoh);
    let zoh = SrivcOptions {
        input_hold: SignalHold::Zoh,
        ..SrivcOptions::default()
    };
    let id = identify(&u, &y, TS, &zoh).unwrap();
    let e = rel_err(&id.model);
    println!("ZOH data, ZOH hold: {:?} rel {e:?}", id.model);
    assert!(e.iter().all(|&x| x < 1e-6), "{e:?} {:?}", id.model);
    assert!(id.converged && id.residual_rms < 1e-6);
    assert_eq!(id.input_hold, SignalHold::Zoh);
    // The record's own hold reproduces the fit; the other one does not.
    let fit = id.fit_pct_on(&u, &y, TS, 2.0).unwrap();
    assert!((fit - id.fit_pct).abs() < 1e-9, "{fit} vs {}", id.fit_pct);
    assert_eq!(
        id.simulate(&u, TS),
        id.model.simulate_with(&u, TS, SignalHold::Zoh)
    );
    // ZOH data identified with FOH (or FOH data with ZOH) is off by half a sample.
    let mismatched = identify(&u, &y, TS, &SrivcOptions::default()).unwrap();
    let e = rel_err(&mismatched.model);
    println!("ZOH data, FOH hold: {:?} rel {e:?}", mismatched.model);
    assert!(e[1] > 0.02, "{e:?}");
}

/// The case that motivated `input_hold`: the simulator's pressure is continuous. Integrate the
/// true system driven by the continuous multi-sine (RK4 at 0.05 ms), sample every 5 ms, and
/// identify without noise. FOH recovers the truth to ≤ 1e-3 (the continuous input is not
/// exactly piecewise linear, so not to machine precision); ZOH is biased (a0, b0 by ≈ +7 %).
///
/// What FOH leaves is predictable: a chord between samples exceeds a smooth signal by
/// Ts²/12·ü on average, so the model sees ũ ≈ (1 + ε s²)·u, ε = Ts²/12, and fits
/// G/(1 + ε s²) ≈ b0/((1 + ε a0)s² + a1 s + a0): a1, a0 and b0 all scaled by 1/(1 + ε a0),
/// −a0·Ts²/12 = −8.3e-4 relative, whatever the (low-frequency) excitation.
#[test]
fn continuous_input_needs_foh() {
    let duration = 60.0;
    let u_of_t = multisine_fn(20, duration, 20.0, 90.0);
    let n = (duration / TS).round() as usize;
    let (u, y) = simulate_truth_continuous(TRUTH, u_of_t, n, 100);
    assert_eq!(u, multisine(20, duration, 20.0, 90.0));
    let run = |hold| {
        let opts = SrivcOptions {
            input_hold: hold,
            ..SrivcOptions::default()
        };
        identify(&u, &y, TS, &opts).unwrap()
    };
    let foh = run(SignalHold::Foh);
    let zoh = run(SignalHold::Zoh);
    let (ef, ez) = (rel_err(&foh.model), rel_err(&zoh.model));
    println!(
        "continuous input: FOH {:?} rel {ef:?} (SVF {:?}, SRIVC {:?}), fit {:.6} %
          ZOH {:?} rel {ez:?}, fit {:.6} %",
        foh.model, foh.svf_start, foh.srivc, foh.fit_pct, zoh.model, zoh.fit_pct
    );
    assert!(foh.converged && zoh.converged);
    assert!(ef.iter().all(|&x| x < 1e-3), "FOH {ef:?}");
    let predicted = -TRUTH[1] * TS * TS / 12.0;
    let p = foh.model.as_array();
    for i in 0..3 {
        let signed = p[i] / TRUTH[i] - 1.0;
        assert!(
            (signed / predicted - 1.0).abs() < 0.25,
            "param {i}: {signed:e} vs predicted {predicted:e}"
        );
    }
    // The SRIVC stage alone is close too.
    assert!(max_rel3(&foh.srivc) < 1e-2, "{:?}", foh.srivc);
    assert!(ez[1] > 0.02 && ez[2] > 0.02, "ZOH {ez:?}");
    assert!(
        zoh.model.a0 > TRUTH[1] && zoh.model.b0 > TRUTH[2],
        "{:?}",
        zoh.model
    );
    assert!(
        foh.fit_pct > zoh.fit_pct,
        "{} vs {}",
        foh.fit_pct,
        zoh.fit_pct
    );
}

#[test]
fn noise_free_srivc_alone_is_close() {
    let u = multisine(20, 60.0, 20.0, 90.0);
    let y = simulate_truth(TRUTH, &u);
    let opts = SrivcOptions {
        refine_output_error: false,
        ..SrivcOptions::default()
    };
    let id = identify(&u, &y, TS, &opts).unwrap();
    assert_eq!(id.method, Method::Srivc);
    assert_eq!(id.model, id.srivc);
    assert!(max_rel3(&id.model) < 1e-3, "{:?}", id.model);
    assert!((id.model.offset_deg - 1.5).abs() < 0.05, "{:?}", id.model);
    // Only the SVF start.
    let opts = SrivcOptions {
        refine_output_error: false,
        max_iterations: 0,
        ..SrivcOptions::default()
    };
    let id = identify(&u, &y, TS, &opts).unwrap();
    assert_eq!(id.method, Method::SvfLeastSquares);
    assert_eq!(id.srivc_iterations, 0);
    assert_eq!(id.model, id.svf_start);
}

/// Holding the sampled output for a sample delays it by Ts/2 against the interpolated input;
/// the start estimate of a1 is then biased by about a0·Ts/2 = 1 s⁻¹. Linear interpolation
/// removes it.
#[test]
fn foh_output_removes_half_sample_bias() {
    let u = multisine(20, 60.0, 20.0, 90.0);
    let y = simulate_truth(TRUTH, &u);
    let svf = |hold| {
        let opts = SrivcOptions {
            refine_output_error: false,
            max_iterations: 0,
            output_hold: hold,
            ..SrivcOptions::default()
        };
        identify(&u, &y, TS, &opts).unwrap().model
    };
    let zoh = svf(SignalHold::Zoh);
    let foh = svf(SignalHold::Foh);
    println!("noise-free SVF start: ZOH output {zoh:?}\n FOH output {foh:?}");
    assert!(rel_err(&zoh)[0] > 0.02, "ZOH {zoh:?}");
    assert!(max_rel3(&foh) < 0.005, "FOH {foh:?}");
}

/// SPEC §5 noise check over 20 seeds: σ = 0.5° on the angle, 0.2 kPa on the pressure. The
/// robust 99.7 % interval must hold the truth in at least 19 of 20 runs for every parameter;
/// a1, a0 and b0 must all be within 2 % of the truth in at least 19 of 20 runs, and their mean
/// over the runs within 0.5 % (no bias).
///
/// Why not "every run within 2 %": the excitation band [0, 1] Hz lies far below ωn ≈ 3.2 Hz,
/// so a0 (with a1 and b0 moving along) has σ ≈ 0.94 % here, and the estimator is at that
/// limit (the Monte-Carlo study below: empirical σ matches the white-noise prediction). 2 % is
/// ≈ 2.1σ; 95.5 % of 200 single runs met it for all three parameters.
#[test]
fn noisy_runs_are_covered_by_robust_intervals() {
    let u = multisine(20, 60.0, 20.0, 90.0);
    let mut robust_hits = [0usize; 4];
    let mut naive_hits = [0usize; 4];
    let mut within_2pct = 0;
    let mut mean = [0.0f64; 4];
    for seed in 0..20 {
        let (um, ym) = noisy_record(&u, 0.5, 0.2, 1000 + seed);
        let id = identify(&um, &ym, TS, &SrivcOptions::default()).unwrap();
        within_2pct += usize::from(max_rel3(&id.model) < 0.02);
        let robust = [id.a1, id.a0, id.b0, id.offset];
        let w = &id.white_noise;
        let naive = [w.a1, w.a0, w.b0, w.offset];
        for i in 0..4 {
            robust_hits[i] += usize::from(robust[i].contains(TRUTH[i]));
            naive_hits[i] += usize::from(naive[i].contains(TRUTH[i]));
            mean[i] += id.model.as_array()[i] / 20.0;
        }
        assert!(id.converged, "seed {seed}");
    }
    println!(
        "robust coverage {robust_hits:?}, white-noise coverage {naive_hits:?}, \
         runs within 2 %: {within_2pct}, mean {mean:?}"
    );
    assert!(robust_hits.iter().all(|&h| h >= 19), "{robust_hits:?}");
    assert!(within_2pct >= 19, "{within_2pct}");
    assert!(max_rel3(&TfModel::from_array(mean)) < 0.005, "{mean:?}");
}

/// The refinement does not depend on SRIVC: from the (10 % biased) SVF start alone it reaches
/// the same output-error optimum.
#[test]
fn refinement_from_the_svf_start_reaches_the_same_optimum() {
    let u = multisine(20, 60.0, 20.0, 90.0);
    let (um, ym) = noisy_record(&u, 0.5, 0.2, 31);
    let full = identify(&um, &ym, TS, &SrivcOptions::default()).unwrap();
    let opts = SrivcOptions {
        max_iterations: 0,
        ..SrivcOptions::default()
    };
    let direct = identify(&um, &ym, TS, &opts).unwrap();
    assert!(max_rel3(&direct.svf_start) > 0.05, "{:?}", direct.svf_start);
    assert!(direct.converged);
    let (a, b) = (full.model.as_array(), direct.model.as_array());
    for i in 0..4 {
        assert!((a[i] - b[i]).abs() < 1e-6 * a[i].abs(), "{a:?} vs {b:?}");
    }
}

/// Without the refinement the IV sandwich covers the truth as well.
#[test]
fn noisy_srivc_intervals_cover_truth() {
    let u = multisine(20, 60.0, 20.0, 90.0);
    let opts = SrivcOptions {
        refine_output_error: false,
        ..SrivcOptions::default()
    };
    let mut hits = [0usize; 4];
    for seed in 0..10 {
        let (um, ym) = noisy_record(&u, 0.5, 0.2, 2000 + seed);
        let id = identify(&um, &ym, TS, &opts).unwrap();
        let iv = [id.a1, id.a0, id.b0, id.offset];
        for i in 0..4 {
            hits[i] += usize::from(iv[i].contains(TRUTH[i]));
        }
        assert!(max_rel3(&id.model) < 0.03, "seed {seed}: {:?}", id.model);
    }
    assert!(hits.iter().all(|&h| h >= 9), "{hits:?}");
}

#[test]
fn windows_and_bounds() {
    let u = multisine(20, 60.0, 20.0, 90.0);
    let y = simulate_truth(TRUTH, &u);
    let windows = identify_windows(&u, &y, TS, 8, &SrivcOptions::default());
    assert_eq!(windows.len(), 8);
    let ids: Vec<Identified> = windows.into_iter().map(|r| r.unwrap()).collect();
    for id in &ids {
        assert_eq!(id.samples_used, 1500 - 400);
        assert!(
            rel_err(&id.model).iter().all(|&e| e < 1e-5),
            "{:?}",
            id.model
        );
    }
    let truth = TfModel::from_array(TRUTH);
    let b = ParamBounds::from_identified(&ids).unwrap();
    assert!(b.contains(&truth));
    assert!(ParamBounds::from_identified(&[]).is_none());

    // Noisy windows: the union of intervals and estimates holds the truth and every estimate.
    let (um, ym) = noisy_record(&u, 0.5, 0.2, 77);
    let ids: Vec<Identified> = identify_windows(&um, &ym, TS, 8, &SrivcOptions::default())
        .into_iter()
        .map(|r| r.unwrap())
        .collect();
    let full = identify(&um, &ym, TS, &SrivcOptions::default()).unwrap();
    let mut b = ParamBounds::point(&full.model);
    b.include_identified(&full);
    for id in &ids {
        b.include_identified(id);
    }
    assert!(b.contains(&truth), "{b:?}");
    for id in &ids {
        assert!(b.contains(&id.model));
        assert!(b.min.a0 <= id.a0.ci_low && id.a0.ci_high <= b.max.a0);
    }
    // The windows' union is wider than the full record's own interval.
    assert!(b.max.a0 - b.min.a0 > full.a0.ci_high - full.a0.ci_low);
}

#[test]
fn bad_input_is_an_error() {
    let opts = SrivcOptions::default();
    let u = multisine(20, 20.0, 20.0, 90.0);
    let y = simulate_truth(TRUTH, &u);
    assert!(matches!(
        identify(&u, &y[1..], TS, &opts),
        Err(IdentError::LengthMismatch { .. })
    ));
    assert!(matches!(
        identify(&u[..500], &y[..500], TS, &opts),
        Err(IdentError::TooShort { samples: 500, .. })
    ));
    let mut bad = y.clone();
    bad[123] = f64::NAN;
    assert!(matches!(
        identify(&u, &bad, TS, &opts),
        Err(IdentError::NonFinite {
            signal: "y",
            index: 123,
            ..
        })
    ));
    let mut bad = u.clone();
    bad[7] = f64::INFINITY;
    assert!(matches!(
        identify(&bad, &y, TS, &opts),
        Err(IdentError::NonFinite {
            signal: "u",
            index: 7,
            ..
        })
    ));
    assert!(matches!(
        identify(&u, &y, 0.0, &opts),
        Err(IdentError::InvalidSampleTime { .. })
    ));
    let flat = vec![50.0; u.len()];
    let yflat = simulate_truth(TRUTH, &flat);
    assert!(matches!(
        identify(&flat, &yflat, TS, &opts),
        Err(IdentError::Singular { .. })
    ));
    let bad_opts = SrivcOptions {
        nw_lag_s: -1.0,
        ..SrivcOptions::default()
    };
    assert!(matches!(
        identify(&u, &y, TS, &bad_opts),
        Err(IdentError::Options(ref inv)) if inv.field == "nw_lag_s"
    ));
    let windows = identify_windows(&u, &y[1..], TS, 4, &opts);
    assert!(matches!(windows[0], Err(IdentError::LengthMismatch { .. })));
}

/// SPEC §5 check case (σ = 0.5° on the angle only), seeds 1–5: prints the three stages for
/// the report. Coverage is judged over many seeds by the test above, not on one run here.
#[test]
fn spec_check_case_report() {
    let u = multisine(20, 60.0, 20.0, 90.0);
    let show = |m: &TfModel| {
        format!(
            "({:.2}, {:.1}, {:.1}, d {:.3})",
            m.a1, m.a0, m.b0, m.offset_deg
        )
    };
    for seed in 1..=5 {
        let (_, ym) = noisy_record(&u, 0.5, 0.0, seed);
        let id = identify(&u, &ym, TS, &SrivcOptions::default()).unwrap();
        println!(
            "seed {seed}: SVF {} | SRIVC {} in {} it ({:?}) | OE {} in {} steps | fit {:.2} % | \
             robust 3σ ({:.2}, {:.1}, {:.1}, {:.3}) | white 3σ ({:.2}, {:.1}, {:.1}, {:.3})",
            show(&id.svf_start),
            show(&id.srivc),
            id.srivc_iterations,
            id.srivc_stop,
            show(&id.model),
            id.refine_iterations,
            id.fit_pct,
            3.0 * id.a1.std,
            3.0 * id.a0.std,
            3.0 * id.b0.std,
            3.0 * id.offset.std,
            3.0 * id.white_noise.a1.std,
            3.0 * id.white_noise.a0.std,
            3.0 * id.white_noise.b0.std,
            3.0 * id.white_noise.offset.std,
        );
        assert_eq!(id.srivc_stop, SrivcStop::Converged);
        assert!(id.srivc_iterations <= 10);
        assert!(max_rel3(&id.srivc) < 0.03, "{:?}", id.srivc);
        assert!(max_rel3(&id.model) < 0.03, "{:?}", id.model);
        // The SVF start is biased by the noise in its regressors, SRIVC removes most of it.
        assert!(max_rel3(&id.svf_start) > max_rel3(&id.srivc));
        assert!(id.fit_pct > 95.0, "{}", id.fit_pct);
    }
}

/// The SPEC §3 nonlinear actuator (stiffening, Dahl hysteresis, a Maxwell branch), integrated
/// with RK4 at 0.5 ms under the pressure interpolated linearly between samples (a continuous
/// pressure, like the simulator's), sampled with 0.05° noise. The identified
/// second-order model is then only the best fit (SPEC: lag effects move a0 and b0 a lot), but
/// identification must still converge to a stable model that fits held-out data well.
fn simulate_nonlinear(u: &[f64], seed: u64) -> Vec<f64> {
    let [a1, a0, b0, _] = TRUTH;
    let (cs, theta_c, theta_h, theta_w, beta, tau) = (0.5, 35.0, 0.5, 1.0, 0.02, 0.5);
    let deriv = |s: [f64; 4], p: f64| {
        let [th, om, h, z] = s;
        let spring = a0 * (th + cs * ((th - theta_c).powi(2) - theta_c * theta_c) / 90.0);
        let acc = -spring - a1 * om + b0 * p - a0 * theta_h * h - a0 * beta * (th - z);
        [om, acc, (om - om.abs() * h) / theta_w, (th - z) / tau]
    };
    // Start near rest at the first pressure and let it settle for 3 s.
    let mut s = [b0 / a0 * u[0], 0.0, 0.0, b0 / a0 * u[0]];
    let sub = 10;
    let dt = TS / f64::from(sub);
    // One sample with the pressure moving linearly from p0 to p1.
    let step = |s: &mut [f64; 4], p0: f64, p1: f64| {
        for j in 0..sub {
            let p = |frac: f64| p0 + (p1 - p0) * (f64::from(j) + frac) / f64::from(sub);
            let k1 = deriv(*s, p(0.0));
            let k2 = deriv(std::array::from_fn(|i| s[i] + 0.5 * dt * k1[i]), p(0.5));
            let k3 = deriv(std::array::from_fn(|i| s[i] + 0.5 * dt * k2[i]), p(0.5));
            let k4 = deriv(std::array::from_fn(|i| s[i] + dt * k3[i]), p(1.0));
            for i in 0..4 {
                s[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
    };
    for _ in 0..600 {
        step(&mut s, u[0], u[0]);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 0.05).unwrap();
    u.iter()
        .enumerate()
        .map(|(k, &p)| {
            let y = s[0] + noise.sample(&mut rng);
            step(&mut s, p, u.get(k + 1).copied().unwrap_or(p));
            y
        })
        .collect()
}

#[test]
fn nonlinear_actuator_gives_a_stable_best_fit() {
    let u = multisine(20, 120.0, 20.0, 90.0);
    let y = simulate_nonlinear(&u, 3);
    let half = u.len() / 2;
    let id = identify(&u[..half], &y[..half], TS, &SrivcOptions::default()).unwrap();
    let validation = id
        .model
        .fit_pct_on(&u[half..], &y[half..], TS, 2.0)
        .unwrap();
    println!(
        "nonlinear truth: SVF {:?}\n SRIVC {:?} ({} it, {:?})\n OE {:?} ({} steps)\n \
         fit estimation {:.2} %, validation {validation:.2} %, robust 3σ a0 {:.1}, white 3σ a0 {:.1}",
        id.svf_start,
        id.srivc,
        id.srivc_iterations,
        id.srivc_stop,
        id.model,
        id.refine_iterations,
        id.fit_pct,
        3.0 * id.a0.std,
        3.0 * id.white_noise.a0.std,
    );
    assert!(id.model.is_stable() && id.converged);
    assert!(id.fit_pct > 85.0, "{}", id.fit_pct);
    assert!(validation > 85.0, "{validation}");
    // Coloured (model-error) residuals: the robust interval is wider than the white-noise one.
    assert!(id.a0.std > id.white_noise.a0.std);
}

/// Monte-Carlo study behind the interval tests (slow; run with `--ignored --nocapture`):
/// empirical spread of the estimates over seeds against the reported standard deviations.
#[test]
#[ignore]
fn monte_carlo_interval_study() {
    for sigma_u in [0.0, 0.2] {
        monte_carlo(sigma_u);
    }
}

fn monte_carlo(sigma_u: f64) {
    let u = multisine(20, 60.0, 20.0, 90.0);
    let runs = 200;
    let mut est = Vec::new();
    let mut rstd = [0.0; 4];
    let mut nstd = [0.0; 4];
    let mut hits = [0usize; 4];
    let mut nhits = [0usize; 4];
    let mut svf = [0.0; 4];
    for seed in 0..runs {
        let (um, ym) = noisy_record(&u, 0.5, sigma_u, 5000 + seed);
        let id = identify(&um, &ym, TS, &SrivcOptions::default()).unwrap();
        let r = [id.a1, id.a0, id.b0, id.offset];
        let w = &id.white_noise;
        let n = [w.a1, w.a0, w.b0, w.offset];
        for i in 0..4 {
            rstd[i] += r[i].std / runs as f64;
            nstd[i] += n[i].std / runs as f64;
            hits[i] += usize::from(r[i].contains(TRUTH[i]));
            nhits[i] += usize::from(n[i].contains(TRUTH[i]));
            svf[i] += id.svf_start.as_array()[i] / runs as f64;
        }
        est.push(id.model.as_array());
    }
    let mean: [f64; 4] = [0, 1, 2, 3].map(|i| est.iter().map(|e| e[i]).sum::<f64>() / runs as f64);
    let sd: [f64; 4] = [0, 1, 2, 3].map(|i| {
        (est.iter().map(|e| (e[i] - mean[i]).powi(2)).sum::<f64>() / (runs as f64 - 1.0)).sqrt()
    });
    let within2: usize = est
        .iter()
        .filter(|e| (0..3).all(|i| (e[i] - TRUTH[i]).abs() < 0.02 * TRUTH[i]))
        .count();
    println!(
        "sigma_u {sigma_u}: mean {mean:?}\nempirical sd {sd:?}\nrobust sd {rstd:?}\nwhite sd {nstd:?}"
    );
    println!(
        "robust hits {hits:?} white hits {nhits:?} of {runs}; all three within 2 %: {within2}"
    );
    println!("mean SVF start {svf:?}");
}

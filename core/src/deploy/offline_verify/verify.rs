//! The checks, in order: the signature against a pinned key, the table's identity, the
//! certificate again in f64 and exactly, the guarantee, the predictor, the expiry.

use super::pinned_keys::PinnedKey;
use super::report::{Check, Policy, VerifyReport};
use super::signed_input::SignedInput;
use crate::certificate::exact::{prove_exact, ExactClaim};
use crate::certificate::guarantee::{self, GuaranteeClaim};
use crate::certificate::{certify_controller, certify_observer, ControllerClaim};
use crate::model::gains::gains_from_rows;
use crate::model::matrix::from_rows;
use crate::model::polytope::Polytope;
use crate::table::gain_table::{table_id, GainTable};
use crate::table::specification::TableSpecification;
use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use base64::Engine;
use ed25519_dalek::Signature;
use time::OffsetDateTime;

/// The checks so far, in order; a check that fails is recorded, and the caller decides whether
/// the next one can still run.
pub(super) struct Checks(pub(super) Vec<Check>);

impl Checks {
    fn add(&mut self, name: &'static str, holds: bool, detail: impl Into<String>) -> bool {
        self.0.push(Check { name, holds, detail: detail.into() });
        holds
    }
}

fn rfc3339(t: OffsetDateTime) -> String {
    t.format(&time::format_description::well_known::Rfc3339).unwrap_or_default()
}

/// Verifies `jws` against `keys` at time `now`, with what the robot requires in `policy`.
pub fn verify(jws: &str, keys: &[PinnedKey], now: OffsetDateTime, policy: Policy) -> VerifyReport {
    verify_after(Vec::new(), jws, keys, now, policy)
}

/// [`verify`] of a compact JWS or a GET document; a document also needs its unsigned `id` and
/// `table` to be the JWS payload's (the `document` check, first).
pub fn verify_input(
    input: &SignedInput,
    keys: &[PinnedKey],
    now: OffsetDateTime,
    policy: Policy,
) -> VerifyReport {
    verify_after(input.document_check().into_iter().collect(), &input.jws, keys, now, policy)
}

fn verify_after(
    first: Vec<Check>,
    jws: &str,
    keys: &[PinnedKey],
    now: OffsetDateTime,
    policy: Policy,
) -> VerifyReport {
    let mut checks = Checks(first);
    let mut report = VerifyReport {
        accepted: false,
        table_id: None,
        kid: None,
        not_after: None,
        verdict: None,
        claim: None,
        checks: Vec::new(),
        reasons: Vec::new(),
    };
    run(jws, keys, now, policy, &mut checks, &mut report);
    report.reasons =
        checks.0.iter().filter(|c| !c.holds).map(|c| format!("{}: {}", c.name, c.detail)).collect();
    report.accepted = !checks.0.is_empty() && checks.0.iter().all(|c| c.holds);
    report.checks = checks.0;
    report
}

fn run(
    jws: &str,
    keys: &[PinnedKey],
    now: OffsetDateTime,
    policy: Policy,
    checks: &mut Checks,
    report: &mut VerifyReport,
) {
    // 1. The compact serialization and the header.
    let parts: Vec<&str> = jws.trim().split('.').collect();
    let [header_b64, payload_b64, signature_b64] = parts[..] else {
        checks.add(
            "format",
            false,
            format!("a compact JWS has 3 dot-separated parts, this has {}", parts.len()),
        );
        return;
    };
    let header = URL_SAFE_NO_PAD
        .decode(header_b64)
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .filter(serde_json::Value::is_object);
    let Some(header) = header else {
        checks.add("format", false, "the protected header is not base64url JSON");
        return;
    };
    let alg = header["alg"].as_str().unwrap_or("");
    if !checks.add(
        "algorithm",
        matches!(alg, "EdDSA" | "Ed25519"),
        format!("alg {alg:?} (accepted: EdDSA, Ed25519)"),
    ) {
        return;
    }
    // 2. The pinned key named by kid.
    let Some(kid) = header["kid"].as_str() else {
        checks.add("key", false, "the header names no kid");
        return;
    };
    report.kid = Some(kid.to_string());
    let Some(pinned) = keys.iter().find(|k| k.kid == kid) else {
        let known: Vec<&str> = keys.iter().map(|k| k.kid.as_str()).collect();
        checks.add("key", false, format!("signed by an unknown key {kid} (pinned: {})", known.join(", ")));
        return;
    };
    checks.add("key", true, format!("kid {kid} is pinned"));
    // 3. The signature over exactly `header.payload`.
    let signature = URL_SAFE_NO_PAD.decode(signature_b64).ok().and_then(|b| Signature::from_slice(&b).ok());
    let signing_input = &jws.trim()[..header_b64.len() + 1 + payload_b64.len()];
    let valid = signature.is_some_and(|s| pinned.key.verify_strict(signing_input.as_bytes(), &s).is_ok());
    if !checks.add(
        "signature",
        valid,
        if valid {
            "Ed25519 signature valid"
        } else {
            "the Ed25519 signature does not verify: altered or forged"
        },
    ) {
        return;
    }
    // 4. The payload is a gain table.
    let table = URL_SAFE_NO_PAD
        .decode(payload_b64)
        .map_err(|e| e.to_string())
        .and_then(|b| serde_json::from_slice::<GainTable>(&b).map_err(|e| e.to_string()));
    let table = match table {
        Ok(t) => t,
        Err(e) => {
            checks.add("payload", false, format!("the payload is not a gain table: {e}"));
            return;
        }
    };
    report.table_id = Some(table.id.clone());
    report.not_after = table.not_after.clone();
    checks.add("payload", true, "a gain table");
    check_identity(&table, checks);
    check_predictor(&table, checks);
    check_certificate(&table, policy, checks, report);
    check_expiry(&table, now, policy.allow_expired, checks);
}

/// The id, the specification hash and the signer's key id agree with the contents.
fn check_identity(table: &GainTable, checks: &mut Checks) {
    let spec_json = serde_json::to_string(&table.specification).expect("a specification serializes");
    let hash = TableSpecification::from_json(&spec_json).map(|s| s.hash());
    let ok = hash.as_ref().is_ok_and(|h| {
        *h == table.provenance.specification_hash
            && table.id == table_id(h)
            && table.not_after == table.specification.not_after
    });
    checks.add(
        "identity",
        ok,
        match hash {
            Ok(h) if ok => format!("id {} = SHA-256 of the specification {h}", table.id),
            Ok(h) => format!(
                "the specification hashes to {h}, the table claims id {} and hash {} (not_after {:?} vs {:?})",
                table.id, table.provenance.specification_hash, table.not_after, table.specification.not_after
            ),
            Err(e) => format!("the specification does not parse: {e}"),
        },
    );
}

/// Relative residual a published rightmost root may leave in `s + l e^(-s tau) = 0`, against the
/// size of its terms `|s| + |l e^(-s tau)|`. The service solves for the root to about 1e-15
/// relative (Halley on Lambert W) and publishes it in shortest round-trip form, so its residual
/// is rounding, ~1e-16 of the terms; at the double root of the default gain (`l tau = 1/e`) the
/// root itself is only accurate to ~1e-8 but the residual is quadratic in that error (the
/// derivative vanishes there), still ~1e-16. 1e-9 leaves six orders of room for the robot's own
/// `exp`, and refuses a root moved by more than about 1e-9 of its size (3e-5 at the double root).
const ROOT_RESIDUAL: f64 = 1e-9;

/// How far below -1 the real part of `s tau` may lie at the double root `l tau = 1/e`, where
/// the principal branch (W0) meets the next real one (W-1) at `s tau = -1` and a computed root is
/// accurate to ~1e-8 either side of it.
const BRANCH_SLACK: f64 = 1e-6;

fn or_null(x: Option<f64>) -> String {
    x.map_or("null".to_string(), |x| x.to_string())
}

/// The predictor observer re-checked from the table's published numbers, never from its `stable`
/// flag: each axis' estimation error obeys `phi' = -l phi(t - tau)`, which decays exactly when
/// `0 < l tau < pi/2` (decided on the published f64 `l` and `tau`; with no delay, when l > 0). A
/// delay needs a gain. The published analysis must be that of this gain and delay (`l tau`, the
/// flag, `pi/(2 l)`), and its rightmost root a root of `s + l e^(-s tau) = 0` (within
/// [`ROOT_RESIDUAL`]) on the principal branch (`|Im s tau| < pi`, `Re s tau >= -1`: the rightmost
/// of all roots) with `Re s < 0`. The gain and delay a robot runs must be those its
/// specification (hashed into the id) prescribes: `delay.predictor_gain`, else `1/(e tau)`, none
/// at tau = 0.
pub(super) fn check_predictor(table: &GainTable, checks: &mut Checks) {
    use crate::model::predictor::GainSource;
    use nalgebra::Complex;
    use std::f64::consts::{E, FRAC_PI_2, PI};
    let p = &table.predictor;
    let a = &p.analysis;
    let tau = p.tau;
    let mut failed: Vec<String> = Vec::new();
    let tau_valid = tau.is_finite() && tau >= 0.0;
    if !tau_valid {
        failed.push(format!("tau = {tau} s is not a finite delay >= 0"));
    }
    let mut stable_now = None;
    match p.gain {
        None if tau > 0.0 => failed.push(format!(
            "no gain for the delay tau = {tau} s > 0: no predictor would compensate the delayed measurements"
        )),
        None => {
            stable_now = Some(true);
            let published = [
                a.gain_delay_product,
                a.decay_rate,
                a.largest_tolerated_delay,
                a.rightmost_root.map(|r| r.re),
            ];
            if published.iter().any(Option::is_some) {
                failed.push(
                    "no gain, yet an analysis of one (l tau, root, decay, tolerated delay) is published"
                        .into(),
                );
            }
        }
        Some(l) => {
            let lt = l * tau;
            let stable = if tau > 0.0 { 0.0 < lt && lt < FRAC_PI_2 } else { tau == 0.0 && l > 0.0 };
            stable_now = Some(stable);
            let below_pi_2 = lt < FRAC_PI_2;
            if tau == 0.0 && !stable {
                failed.push(format!("l = {l} is not above 0: with no delay phi' = -l phi does not decay"));
            } else if tau_valid && !below_pi_2 {
                failed.push(format!(
                    "l tau = {lt} >= pi/2 (l = {l} 1/s, tau = {tau} s): the delayed loop phi' = -l phi(t - tau) is unstable (stable gains are below pi/(2 tau) = {})",
                    FRAC_PI_2 / tau
                ));
            } else if tau_valid && !stable {
                failed.push(format!(
                    "l tau = {lt} is not above 0 (l = {l} 1/s, tau = {tau} s): the loop phi' = -l phi(t - tau) does not decay"
                ));
            }
            if a.gain_delay_product != Some(lt) {
                failed.push(format!(
                    "gain_delay_product {} is not l tau = {lt}",
                    or_null(a.gain_delay_product)
                ));
            }
            let tolerated = (l > 0.0).then(|| FRAC_PI_2 / l);
            if a.largest_tolerated_delay != tolerated {
                failed.push(format!(
                    "largest_tolerated_delay {} is not pi/(2 l) = {}",
                    or_null(a.largest_tolerated_delay),
                    or_null(tolerated)
                ));
            }
            match a.rightmost_root {
                None => failed.push(format!("no rightmost root is published for the gain l = {l}")),
                Some(root) => {
                    let s = Complex::new(root.re, root.im);
                    let delayed = (-s * tau).exp() * l;
                    let (residual, size) = ((s + delayed).norm(), s.norm() + delayed.norm());
                    let solves = residual <= ROOT_RESIDUAL * size;
                    if !solves {
                        failed.push(format!(
                            "the rightmost root {:?} {:+?}i does not solve s + l e^(-s tau) = 0: residual {:.2e} of its terms' size, above {ROOT_RESIDUAL:e}",
                            root.re,
                            root.im,
                            residual / size
                        ));
                    }
                    let w = s * tau;
                    let principal = w.im.abs() < PI && w.re >= -1.0 - BRANCH_SLACK;
                    if !principal {
                        failed.push(format!(
                            "the published root is not the rightmost: s tau = {:?} {:+?}i is off the principal branch (|Im| < pi, Re >= -1)",
                            w.re, w.im
                        ));
                    }
                    let decays = root.re < 0.0;
                    if !decays {
                        failed.push(format!(
                            "the rightmost root has Re(s) = {} >= 0: the estimation error does not decay",
                            root.re
                        ));
                    }
                    if a.decay_rate != Some(-root.re) {
                        failed.push(format!(
                            "decay_rate {} is not -Re(rightmost root) = {}",
                            or_null(a.decay_rate),
                            -root.re
                        ));
                    }
                }
            }
        }
    }
    if let Some(stable) = stable_now.filter(|s| *s != a.stable) {
        failed.push(format!("the table says stable = {}, the published l and tau give {stable}", a.stable));
    }
    if a.tau != tau || a.gain != p.gain {
        failed.push(format!(
            "the analysis is of tau = {} s and gain {}, the predictor runs tau = {tau} s and gain {}",
            a.tau,
            or_null(a.gain),
            or_null(p.gain)
        ));
    }
    // What the specification, hashed into the id, prescribes.
    let delay = &table.specification.specification.delay;
    let (gain, source) = match (delay.predictor_gain, delay.tau > 0.0) {
        (Some(l), _) => (Some(l), GainSource::Given),
        (None, true) => (Some(1.0 / (E * delay.tau)), GainSource::FastestDecay),
        (None, false) => (None, GainSource::NoDelay),
    };
    if tau != delay.tau || p.gain != gain {
        failed.push(format!(
            "the predictor runs tau = {tau} s and gain {}, the specification prescribes tau = {} s and gain {} (delay.predictor_gain, else 1/(e tau), none at tau = 0)",
            or_null(p.gain),
            delay.tau,
            or_null(gain)
        ));
    }
    if a.gain_source != source {
        let name = |g: GainSource| serde_json::to_string(&g).unwrap_or_default();
        failed.push(format!(
            "gain_source {} is not the specification's {}",
            name(a.gain_source),
            name(source)
        ));
    }
    let holds = failed.is_empty();
    let detail = if holds {
        match (p.gain, &a.rightmost_root) {
            (Some(l), Some(root)) => format!(
                "l tau = {} < pi/2 (l = {l} 1/s, tau = {tau} s): the delayed loop phi' = -l phi(t - tau) is stable, its rightmost root {:?} {:+?}i solves s + l e^(-s tau) = 0",
                l * tau,
                root.re,
                root.im
            ),
            _ => "no delay and no gain: no predictor runs".into(),
        }
    } else {
        failed.join("; ")
    };
    checks.add("predictor", holds, detail);
}

/// Lemma 1 + 2 and Lemma 3 re-checked from the table's matrices on the rebuilt polytope.
fn check_certificate(table: &GainTable, policy: Policy, checks: &mut Checks, report: &mut VerifyReport) {
    let spec = match table.specification.specification.clone().validate() {
        Ok(s) => s,
        Err(e) => {
            checks.add("specification", false, format!("the specification is not valid: {e}"));
            return;
        }
    };
    let polytope = Polytope::from_spec(&spec);
    let premises_match = table.membership.premises.len() == 4
        && table.membership.premises.iter().zip(&polytope.premises).all(|(a, b)| a == b);
    checks.add(
        "premise_bounds",
        premises_match,
        if premises_match {
            "the table's premise bounds are the polytope's".to_string()
        } else {
            "the table's premise bounds differ from the polytope of its specification".to_string()
        },
    );
    let gains = gains_from_rows(&table.controller.gains, Some(&table.observer.gains));
    let x = from_rows::<3, 3>("controller.lyapunov_x", &table.controller.lyapunov_x);
    let p = from_rows::<3, 3>("observer.lyapunov_p", &table.observer.lyapunov_p);
    let ((f, k), x, p) = match (gains, x, p) {
        (Ok(g), Ok(x), Ok(p)) => (g, x, p),
        (g, x, p) => {
            let e = [g.err(), x.err(), p.err()].into_iter().flatten().next().expect("one failed");
            checks.add("matrices", false, e.to_string());
            return;
        }
    };
    let eb = &spec.error_box;
    let claim = ControllerClaim {
        polytope: &polytope,
        decay_rate: spec.decay_rate,
        sigma_squared: spec.input_limit.sigma_squared,
        initial_error: spec.input_limit.initial_error,
        error_box: eb.bounds(),
    };
    let c = certify_controller(&claim, &f, &x);
    let failing = |fams: &[(&str, &crate::certificate::FamilyMargin)]| -> String {
        fams.iter()
            .filter(|(_, m)| !m.holds)
            .map(|(n, m)| format!("{n} (worst margin {:e} at {})", m.worst_margin, m.worst_at))
            .collect::<Vec<_>>()
            .join(", ")
    };
    checks.add(
        "controller_certificate",
        c.holds,
        if c.holds {
            format!(
                "Lemma 1 (decay rate {}) and Lemma 2 (sigma^2 {}) hold for the table's F_i and X, margins >= {:e}",
                spec.decay_rate, spec.input_limit.sigma_squared, c.margin
            )
        } else {
            format!(
                "fails for the table's F_i and X: {}",
                failing(&[
                    ("X > 0", &c.x_positive),
                    ("Lemma 1 diagonal", &c.lemma1_diagonal),
                    ("Lemma 1 pairs", &c.lemma1_pairs),
                    ("Lemma 2 initial error", &c.lemma2_initial_error),
                    ("Lemma 2 input", &c.lemma2_input),
                ])
            )
        },
    );
    let o = certify_observer(&polytope, &k, &p, spec.observer.decay_rate);
    checks.add(
        "observer_certificate",
        o.holds,
        if o.holds {
            format!("Lemma 3 (decay rate {}) holds for the table's K_i and P", spec.observer.decay_rate)
        } else {
            format!(
                "fails for the table's K_i and P: {}",
                failing(&[
                    ("P > 0", &o.p_positive),
                    ("Lemma 3 diagonal", &o.lemma3_diagonal),
                    ("Lemma 3 pairs", &o.lemma3_pairs),
                ])
            )
        },
    );
    check_exact(table, &spec, checks);
    check_guarantee(table, &spec, policy, checks, report);
    let claimed = table.certificate.holds;
    checks.add(
        "claimed_certificate",
        claimed,
        if claimed {
            "the table claims its certificate holds"
        } else {
            "the table itself says it is not certified"
        },
    );
}

/// Every LMI proven again in exact arithmetic from the table's published numbers (its premise
/// bounds, matrices and specification), independently of what the table's certificate says.
fn check_exact(table: &GainTable, spec: &crate::spec::specification::ValidSpec, checks: &mut Checks) {
    let claim = ExactClaim::new(spec, &table.membership.premises, &table.controller, &table.observer);
    let exact = prove_exact(&claim);
    let detail = if exact.holds {
        format!(
            "all {} conditions of Lemmas 1-3 proven for the table's exact numbers with margin {}",
            exact.checked, exact.margin
        )
    } else {
        let shown: Vec<&str> = exact.failed.iter().take(8).map(String::as_str).collect();
        let more = exact.failed.len() - shown.len();
        format!(
            "{} of {} conditions fail for the table's exact numbers: {}{}",
            exact.failed.len(),
            exact.checked,
            shown.join(", "),
            if more > 0 { format!(", and {more} more") } else { String::new() }
        )
    };
    checks.add("exact_certificate", exact.holds, detail);
}

/// The guarantee stated again from the table's numbers, the published one re-proven against
/// them, and, when the robot requires it, the requested initial error covered.
fn check_guarantee(
    table: &GainTable,
    spec: &crate::spec::specification::ValidSpec,
    policy: Policy,
    checks: &mut Checks,
    report: &mut VerifyReport,
) {
    let mut recomputed = crate::synthesis::guarantee_of(spec, &table.controller);
    // The coverable fraction's gains are not in the table: it is the table's word, restated.
    let fraction = table.guarantee.as_ref().and_then(|g| g.coverable_fraction.clone());
    if !recomputed.initial_error_covered && fraction.is_some() {
        recomputed = guarantee::with_fraction(recomputed, fraction, spec.delay.tau);
    }
    let claim = GuaranteeClaim::new(spec, &table.controller.lyapunov_x, guarantee::PROVEN_EXACTLY);
    let (holds, detail) = match &table.guarantee {
        None => (
            recomputed.proof.holds,
            "the table predates the guarantee: stated from its numbers only".to_string(),
        ),
        Some(published) => {
            let mut failed = guarantee::check_published(published, &claim);
            if table.verdict != Some(published.verdict) {
                failed.push(format!(
                    "verdict {:?} is not the guarantee's {:?}",
                    table.verdict, published.verdict
                ));
            }
            if failed.is_empty() {
                (
                    true,
                    format!(
                        "re-proven exactly: covered level {}, initial error level {}, input bound {} (a coverable fraction is not: its gains are not in the table)",
                        published.covered_level, published.initial_error_level, published.input_bound
                    ),
                )
            } else {
                (false, format!("the published guarantee does not hold: {}", failed.join("; ")))
            }
        }
    };
    checks.add("guarantee", holds && recomputed.proof.holds, detail);
    if policy.require_covered {
        let covered = recomputed.initial_error_covered;
        checks.add(
            "coverage",
            covered,
            if covered {
                format!("the proof covers the requested initial error (level {} <= {})", recomputed.initial_error_level, recomputed.covered_level)
            } else {
                format!("the proof does not cover the requested initial error: its level {} exceeds the covered level {} (its run is simulated only)", recomputed.initial_error_level, recomputed.covered_level)
            },
        );
    }
    report.verdict = Some(recomputed.verdict);
    report.claim = Some(recomputed.claim);
}

fn check_expiry(table: &GainTable, now: OffsetDateTime, allow_expired: bool, checks: &mut Checks) {
    let Some(not_after) = &table.not_after else {
        checks.add("expiry", true, "no not_after: the table does not expire");
        return;
    };
    match crate::table::specification::parse_rfc3339("not_after", not_after) {
        Err(e) => {
            checks.add("expiry", false, e.to_string());
        }
        Ok(t) if now <= t => {
            checks.add("expiry", true, format!("valid until {not_after} (now {})", rfc3339(now)));
        }
        Ok(_) if allow_expired => {
            checks.add("expiry", true, format!("expired at {not_after} (now {}), allowed", rfc3339(now)));
        }
        Ok(_) => {
            checks.add("expiry", false, format!("expired at {not_after} (now {})", rfc3339(now)));
        }
    }
}

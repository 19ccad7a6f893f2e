//! Tick positions and labels: round steps (1, 2, 5 x 10^k), as many as fit.

/// One tick: its position on the axis (log10 of the value on a log axis)
/// and its label.
#[derive(Clone, Debug, PartialEq)]
pub struct Tick {
    /// Position in axis units.
    pub at: f64,
    /// Label text.
    pub label: String,
}

/// The smallest of 1, 2, 5 x 10^k that is at least `raw`.
pub fn nice_step(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let mag = 10f64.powf(raw.log10().floor());
    let n = raw / mag;
    mag * if n <= 1.0 + 1e-9 {
        1.0
    } else if n <= 2.0 + 1e-9 {
        2.0
    } else if n <= 5.0 + 1e-9 {
        5.0
    } else {
        10.0
    }
}

const SUPERSCRIPT: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];

/// `10ⁿ` with a superscript exponent (and a typographic minus).
fn power_of_ten(n: i32) -> String {
    let mut s = String::from("10");
    if n < 0 {
        s.push('⁻');
    }
    for d in n.unsigned_abs().to_string().bytes() {
        s.push(SUPERSCRIPT[usize::from(d - b'0')]);
    }
    s
}

/// A typographic minus instead of a hyphen.
fn minus(s: String) -> String {
    s.replace('-', "\u{2212}")
}

/// `v` in scientific notation: `m×10ⁿ`, or `10ⁿ` when `m` is 1.
fn scientific(v: f64) -> String {
    let e = v.abs().log10().floor() as i32;
    let m = v / 10f64.powi(e);
    let m = (m * 10.0).round() / 10.0;
    if (m - 1.0).abs() < 1e-9 {
        power_of_ten(e)
    } else if (m + 1.0).abs() < 1e-9 {
        minus(format!("-{}", power_of_ten(e)))
    } else {
        minus(format!("{m}×{}", power_of_ten(e)))
    }
}

/// A label for `v` on an axis whose ticks are `step` apart: as many
/// decimals as the step needs, scientific for very large or small values.
pub fn format_value(v: f64, step: f64) -> String {
    let a = v.abs();
    // Zero without a sign, with the decimals of its neighbours.
    let v = if a < step * 1e-6 { 0.0 } else { v };
    if v != 0.0 && (a >= 1e5 || step < 1e-4) {
        return scientific(v);
    }
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10() - 1e-9).ceil().max(0.0) as usize
    };
    minus(format!("{v:.decimals$}"))
}

/// Ticks on `lo..hi`, `step` apart.
fn stepped(lo: f64, hi: f64, step: f64) -> Vec<Tick> {
    let first = (lo / step - 1e-9).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    (first..=last.min(first + 1000))
        .map(|k| {
            let v = k as f64 * step;
            Tick {
                at: v,
                label: format_value(v, step),
            }
        })
        .collect()
}

/// At most `max` ticks on the linear axis `lo..hi`, but two if `max`
/// round steps would leave only one in range.
pub fn linear(lo: f64, hi: f64, max: usize) -> Vec<Tick> {
    let span = hi - lo;
    if !(span.is_finite() && span > 0.0) {
        return Vec::new();
    }
    let mut ticks = Vec::new();
    for n in max.max(1)..=max.max(1) + 8 {
        ticks = stepped(lo, hi, nice_step(span / n as f64));
        if ticks.len() >= 2 {
            break;
        }
    }
    ticks
}

/// At most `max` ticks on a log axis whose ends are `lo..hi` in log10
/// units: whole decades labelled `10ⁿ` when three or more are in range,
/// else values 1, 2, 5 x 10^k (or fewer of them) labelled plainly.
pub fn log(lo: f64, hi: f64, max: usize) -> Vec<Tick> {
    let max = max.max(2);
    let (first, last) = ((lo - 1e-9).ceil() as i64, (hi + 1e-9).floor() as i64);
    let decades = (last - first + 1).max(0) as usize;
    if decades >= 3 {
        let every = [1, 2, 3, 5, 10, 20, 50]
            .into_iter()
            .find(|&e| decades.div_ceil(e) <= max)
            .unwrap_or(100);
        return (first..=last)
            .filter(|d| d.rem_euclid(every as i64) == 0)
            .map(|d| Tick {
                at: d as f64,
                label: power_of_ten(d as i32),
            })
            .collect();
    }
    for mantissas in [&[1.0, 2.0, 5.0][..], &[1.0, 3.0][..], &[1.0][..]] {
        let mut ticks = Vec::new();
        for d in (lo.floor() as i64)..=(hi.ceil() as i64) {
            for &m in mantissas {
                let v = m * 10f64.powi(d as i32);
                let at = v.log10();
                if at >= lo - 1e-9 && at <= hi + 1e-9 {
                    ticks.push(Tick {
                        at,
                        label: format_value(v, 10f64.powi(d as i32)),
                    });
                }
            }
        }
        if ticks.len() >= 2 && ticks.len() <= max {
            return ticks;
        }
    }
    // Less than a factor of ten: evenly spaced values on the log axis.
    let (a, b) = (10f64.powf(lo), 10f64.powf(hi));
    linear(a, b, max)
        .into_iter()
        .filter(|t| t.at > 0.0)
        .map(|t| Tick {
            at: t.at.log10(),
            label: t.label,
        })
        .collect()
}

//! The checks that a blob's two numeric copies describe one model: every fixed-point table,
//! bias and LayerNorm parameter equals what the writer derives from its f32 copy (with the
//! fractional bits the writer derives), every quantized weight equals the writer's
//! rounding of its f32 weight with its row's fractional bits, the schedule and
//! time-embedding tables equal what the header's K, widths and std floor imply, and every
//! normalisation bound and f32 weight lies inside the range the fixed path can represent.
//! A blob that failed one of them would run two different networks on the two paths, so
//! it is rejected at load time instead of disagreeing silently at run time.
//!
//! Not for single-value checks (finite, ordered, bounded; see `model`). The weights of a
//! fixed-only blob have no f32 copy and are checked for their ranges only.

use crate::error::ModelError;
use crate::schedule;
use crate::spec::ModelSpec;
use crate::writer::{
    VALUE_RANGE, obs_offset, obs_scale_of, quantize_weight, row_scale8, table_frac_bits,
    weight_frac_bits, weight_qmax, weight_residual,
};

use super::header::{to_q, to_q16, to_q24};
use super::layout::SCHED_COLS;
use super::model::{LayerView, Tables};

/// Largest |value| of a normalisation bound or an f32 weight: the fixed path holds the
/// bounds in Q16.16 and the weights as integers with 0 or more fractional bits, so a
/// value beyond ±32767 cannot be represented there.
pub const FIXED_RANGE: f32 = 32767.0;

fn f32s(b: &[u8]) -> impl Iterator<Item = f32> + '_ {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
}

fn i32s(b: &[u8]) -> impl Iterator<Item = i32> + '_ {
    b.chunks_exact(4)
        .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]))
}

/// `q` holds exactly `conv` of each value of `f`, and as many values.
fn q_of(q: &[u8], mut f: impl Iterator<Item = f64>, conv: impl Fn(f64) -> i32) -> bool {
    i32s(q).all(|v| f.next().is_some_and(|x| conv(x) == v)) && f.next().is_none()
}

fn q16_of(q: &[u8], f: impl Iterator<Item = f64>) -> bool {
    q_of(q, f, to_q16)
}

fn q24_of(q: &[u8], f: impl Iterator<Item = f64>) -> bool {
    q_of(q, f, to_q24)
}

/// `b` holds exactly the f32 rounding of each value of `f`, and as many values.
fn f32_of(b: &[u8], mut f: impl Iterator<Item = f64>) -> bool {
    f32s(b).all(|v| {
        f.next()
            .is_some_and(|x| (x as f32).to_bits() == v.to_bits())
    }) && f.next().is_none()
}

fn disagree(what: &'static str) -> ModelError {
    ModelError::BadValue(what)
}

/// Normalisation tables: bounds inside the fixed range, Q16.16 copies of the minima and of
/// the action half-ranges (max − min + 10⁻⁶)/2, and the observation scales 2/(max − min +
/// 10⁻⁶) with the fractional bits the writer gives each.
pub(crate) fn check_normalisation(t: &Tables<'_>) -> Result<(), ModelError> {
    let bounds = [t.obs_min, t.obs_max, t.act_min, t.act_max];
    if !bounds
        .iter()
        .all(|b| f32s(b).all(|v| v.abs() <= FIXED_RANGE))
    {
        return Err(disagree(
            "normalization bound beyond ±32767 (the fixed path's range)",
        ));
    }
    let obs_scale = f32s(t.obs_min)
        .zip(f32s(t.obs_max))
        .map(|(a, b)| obs_scale_of(f64::from(a), f64::from(b)));
    let act_half = f32s(t.act_min)
        .zip(f32s(t.act_max))
        .map(|(a, b)| (f64::from(b) - f64::from(a) + 1e-6) / 2.0);
    let scales_agree = t.obs_min.len() == 4 * t.obs_scale_frac.len()
        && obs_scale
            .zip(t.obs_scale_frac)
            .zip(i32s(t.obs_scale_q))
            .all(|((x, &f), q)| {
                let frac = table_frac_bits(x);
                u32::from(f) == frac && to_q(x, frac) == q
            });
    let offsets = f32s(t.obs_min)
        .zip(f32s(t.obs_max))
        .map(|(a, b)| obs_offset(f64::from(a), f64::from(b)));
    let agree = q16_of(t.obs_min_q, f32s(t.obs_min).map(f64::from))
        && q24_of(t.obs_offset_q, offsets)
        && scales_agree
        && t.obs_scale_q.len() == t.obs_scale_frac.len() * 4
        && q16_of(t.act_min_q, f32s(t.act_min).map(f64::from))
        && q16_of(t.act_scale_q, act_half);
    if agree {
        Ok(())
    } else {
        Err(disagree(
            "fixed-point normalization table disagrees with its f32 copy",
        ))
    }
}

/// The sampler rows (f32, and fixed point with the writer's fractional bits) and the time
/// embedding (f32 and Q8.24) equal what the writer computes from the header's K, std floor
/// and time-embedding width.
pub(crate) fn check_schedule(spec: &ModelSpec, t: &Tables<'_>) -> Result<(), ModelError> {
    let k = spec.k_steps as usize;
    let floor = f64::from(spec.std_floor);
    let rows = || {
        (0..k * SCHED_COLS)
            .map(move |i| schedule::sampler_row(i / SCHED_COLS, k, floor)[i % SCHED_COLS])
    };
    let td = spec.time_dim as usize;
    let temb = || (0..k * td).map(move |i| schedule::time_embedding(i / td, td, i % td));
    let frac = table_frac_bits(rows().fold(0.0, |m, v| m.max(v.abs())));
    let agree = f32_of(t.sched, rows())
        && frac == t.sched_frac
        && q_of(t.sched_q, rows(), |v| to_q(v, frac))
        && f32_of(t.temb, temb())
        && q24_of(t.temb_q, temb());
    if agree {
        Ok(())
    } else {
        Err(disagree(
            "sampler or time-embedding table disagrees with the header's schedule",
        ))
    }
}

/// One layer: f32 weights inside the fixed range and f32 biases and LayerNorm parameters
/// inside Q8.24's; with f32 weights present, each output row's fractional bits, the
/// quantized weights and the Q8.24 bias and LayerNorm parameters are exactly what the
/// writer derives from them.
pub(crate) fn check_layer(l: &LayerView<'_>, weight_bits: u8) -> Result<(), ModelError> {
    if l.w_f32.is_empty() {
        return Ok(());
    }
    if !f32s(l.w_f32).all(|w| w.abs() <= FIXED_RANGE) {
        return Err(disagree(
            "f32 weight beyond ±32767 (the fixed path's range)",
        ));
    }
    let params = [l.b_f32, l.ln_f32.0, l.ln_f32.1];
    if !params
        .iter()
        .all(|b| f32s(b).all(|v| f64::from(v).abs() < VALUE_RANGE))
    {
        return Err(disagree(
            "f32 bias or LayerNorm parameter beyond ±128 (the fixed path's Q8.24 range)",
        ));
    }
    let g = l.geom;
    let (n_in, n_out) = (g.fan_in, g.fan_out);
    // Stored index of (output o, input j): dense `[out][in]`, synaptic `[in][out]`.
    let stored = |o: usize, j: usize| {
        if g.synaptic {
            j * n_out + o
        } else {
            o * n_in + j
        }
    };
    let w_at = |i: usize| {
        l.w_f32
            .get(4 * i..4 * i + 4)
            .map_or(0.0, |c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
    };
    let q_at = |i: usize| -> Option<i32> {
        if weight_bits == 8 {
            l.w_q.get(i).map(|&b| i32::from(b as i8))
        } else {
            l.w_q
                .get(2 * i..2 * i + 2)
                .map(|b| i32::from(i16::from_le_bytes([b[0], b[1]])))
        }
    };
    let lo_at = |i: usize| -> Option<i32> {
        l.w_lo
            .get(2 * i..2 * i + 2)
            .map(|b| i32::from(i16::from_le_bytes([b[0], b[1]])))
    };
    let qmax = weight_qmax(weight_bits);
    let residual = weight_bits == 32;
    let q_bytes = if weight_bits == 8 { 1 } else { 2 };
    let sizes_ok = l.w_frac.len() == n_out
        && l.w_f32.len() == 4 * n_in * n_out
        && l.w_q.len() == q_bytes * n_in * n_out
        && l.w_lo.len() == usize::from(residual) * 2 * n_in * n_out;
    if !sizes_ok {
        return Err(disagree("quantized weight disagrees with its f32 copy"));
    }
    let eight = weight_bits == 8;
    if eight != (l.w_mul.len() == 2 * n_out) {
        return Err(disagree(
            "row multipliers missing or present without 8-bit weights",
        ));
    }
    for (o, &frac) in l.w_frac.iter().enumerate() {
        let scale = if eight {
            // An 8-bit row's (frac, m) need not be the writer's own choice (a blob whose
            // f32 copy was put on the weight grid keeps its rows, although its largest
            // weight may now suggest another pair); the stored pair must reproduce every
            // stored weight from its f32 copy without saturating.
            let scale = row_scale8(u32::from(frac), l.row_mul(o).unwrap_or(0));
            let fits =
                (0..n_in).all(|j| libm::round(f64::from(w_at(stored(o, j))).abs() * scale) <= qmax);
            if !fits {
                return Err(disagree(
                    "an 8-bit weight row's scale saturates its f32 copy",
                ));
            }
            scale
        } else {
            let max_abs = (0..n_in).fold(0.0f64, |m, j| m.max(f64::from(w_at(stored(o, j))).abs()));
            if weight_frac_bits(max_abs as f32, weight_bits) != u32::from(frac) {
                return Err(disagree(
                    "fractional bits of a quantized weight row disagree with its f32 copy",
                ));
            }
            f64::from(1u32 << u32::from(frac).min(24))
        };
        // The writer's rounding, as an integer (exact: the value is integral and within ±q).
        let row_ok = (0..n_in).all(|j| {
            let i = stored(o, j);
            let w = f64::from(w_at(i));
            q_at(i) == Some(quantize_weight(w, scale, qmax))
                && (!residual || lo_at(i) == Some(weight_residual(w, scale)))
        });
        if !row_ok {
            return Err(disagree("quantized weight disagrees with its f32 copy"));
        }
    }
    let params_agree = q24_of(l.b_q, f32s(l.b_f32).map(f64::from))
        && q24_of(l.ln_q.0, f32s(l.ln_f32.0).map(f64::from))
        && q24_of(l.ln_q.1, f32s(l.ln_f32.1).map(f64::from));
    if params_agree {
        Ok(())
    } else {
        Err(disagree(
            "Q8.24 bias or LayerNorm parameter disagrees with its f32 copy",
        ))
    }
}

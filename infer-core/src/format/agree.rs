//! The checks that a blob's two numeric copies describe one model: every Q16.16 table,
//! bias and LayerNorm parameter equals what the writer derives from its f32 copy, every
//! quantized weight equals the writer's rounding of its f32 weight, the schedule and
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
use crate::writer::weight_frac_bits;

use super::header::to_q16;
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

/// `q` holds exactly `to_q16` of each value of `f`, and as many values.
fn q16_of(q: &[u8], mut f: impl Iterator<Item = f64>) -> bool {
    i32s(q).all(|v| f.next().is_some_and(|x| to_q16(x) == v)) && f.next().is_none()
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

/// Normalisation tables: bounds inside the fixed range, and Q16.16 copies of the minima
/// and of the scales the writer derives, 2/(max − min + 10⁻⁶) and (max − min + 10⁻⁶)/2.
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
        .map(|(a, b)| 2.0 / (f64::from(b) - f64::from(a) + 1e-6));
    let act_half = f32s(t.act_min)
        .zip(f32s(t.act_max))
        .map(|(a, b)| (f64::from(b) - f64::from(a) + 1e-6) / 2.0);
    let agree = q16_of(t.obs_min_q, f32s(t.obs_min).map(f64::from))
        && q16_of(t.obs_scale_q, obs_scale)
        && q16_of(t.act_min_q, f32s(t.act_min).map(f64::from))
        && q16_of(t.act_scale_q, act_half);
    if agree {
        Ok(())
    } else {
        Err(disagree(
            "Q16.16 normalization table disagrees with its f32 copy",
        ))
    }
}

/// The sampler rows and the time embedding, f32 and Q16.16, equal what the writer computes
/// from the header's K, std floor and time-embedding width.
pub(crate) fn check_schedule(spec: &ModelSpec, t: &Tables<'_>) -> Result<(), ModelError> {
    let k = spec.k_steps as usize;
    let floor = f64::from(spec.std_floor);
    let rows = || {
        (0..k * SCHED_COLS)
            .map(move |i| schedule::sampler_row(i / SCHED_COLS, k, floor)[i % SCHED_COLS])
    };
    let td = spec.time_dim as usize;
    let temb = || (0..k * td).map(move |i| schedule::time_embedding(i / td, td, i % td));
    let agree = f32_of(t.sched, rows())
        && q16_of(t.sched_q, rows())
        && f32_of(t.temb, temb())
        && q16_of(t.temb_q, temb());
    if agree {
        Ok(())
    } else {
        Err(disagree(
            "sampler or time-embedding table disagrees with the header's schedule",
        ))
    }
}

/// One layer: f32 weights inside the fixed range; with f32 weights present, the
/// quantized weights, their fractional bits and the Q16.16 bias and LayerNorm parameters
/// are exactly what the writer derives from them.
pub(crate) fn check_layer(l: &LayerView<'_>, weight_bits: u8) -> Result<(), ModelError> {
    if l.w_f32.is_empty() {
        return Ok(());
    }
    if !f32s(l.w_f32).all(|w| w.abs() <= FIXED_RANGE) {
        return Err(disagree(
            "f32 weight beyond ±32767 (the fixed path's range)",
        ));
    }
    let max_abs = f32s(l.w_f32).fold(0.0f64, |m, w| m.max(f64::from(w).abs()));
    if weight_frac_bits(max_abs as f32, weight_bits) != l.w_frac {
        return Err(disagree(
            "fractional bits of quantized weights disagree with their f32 copy",
        ));
    }
    let scale = f64::from(1u32 << l.w_frac);
    // The writer's rounding, as an integer (exact: the value is integral and within ±q).
    let rounded = |w: f32, q: f64| libm::round(f64::from(w) * scale).clamp(-q, q) as i32;
    let weights_agree = if weight_bits == 8 {
        l.w_q.len() * 4 == l.w_f32.len()
            && f32s(l.w_f32)
                .zip(l.w_q)
                .all(|(w, &q)| rounded(w, 127.0) == i32::from(q as i8))
    } else {
        l.w_q.len() * 2 == l.w_f32.len()
            && f32s(l.w_f32)
                .zip(l.w_q.chunks_exact(2))
                .all(|(w, q)| rounded(w, 32767.0) == i32::from(i16::from_le_bytes([q[0], q[1]])))
    };
    if !weights_agree {
        return Err(disagree("quantized weight disagrees with its f32 copy"));
    }
    let params_agree = q16_of(l.b_q, f32s(l.b_f32).map(f64::from))
        && q16_of(l.ln_q.0, f32s(l.ln_f32.0).map(f64::from))
        && q16_of(l.ln_q.1, f32s(l.ln_f32.1).map(f64::from));
    if params_agree {
        Ok(())
    } else {
        Err(disagree(
            "Q16.16 bias or LayerNorm parameter disagrees with its f32 copy",
        ))
    }
}

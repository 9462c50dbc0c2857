//! The fixed 128-byte header: its constants, the codec between its bytes and a
//! [`ModelSpec`], and the fixed-point constants it stores beside their f32 originals
//! ([`FixedParams`]). The field table is in the crate docs ("The model blob"). Not for the
//! tensor table (see `layout`) or for the checks that need the whole blob (see `model`).

use crate::error::ModelError;
use crate::fixed_math::LnEps;
use crate::spec::{ModelKind, ModelSpec, SdliParams};

use super::{rd_f32, rd_u16, rd_u32};

/// The first eight bytes of every blob.
pub const MAGIC: [u8; 8] = *b"LSDPMODL";
/// The newest format version this build writes and reads. Version 3: Q8.24 values,
/// per-row power-of-two weight scales, and the observation offset that makes up for the
/// Q16.16 rounding of the observation minima. Version 4 adds, for 8-bit weights only, a
/// multiplier per output row (`TensorKind::WeightMulQ`). A blob carries the oldest
/// version that describes it ([`version_for`]): 16- and 32-bit blobs stay version 3,
/// byte for byte, and 8-bit blobs are version 4. Any other pairing (an older 8-bit blob,
/// a version 2 blob) is refused with `ModelError::UnsupportedVersion`.
pub const FORMAT_VERSION: u16 = 4;

/// The format version of a blob of `spec`: 4 for 8-bit weights, 3 otherwise.
pub const fn version_for(spec: &ModelSpec) -> u16 {
    if spec.weight_bits == 8 { 4 } else { 3 }
}
/// Bytes of the fixed header.
pub const HEADER_LEN: usize = 128;

/// Reads the header fields into a spec (ranges are checked by `ModelSpec::check`).
pub(super) fn parse_header(b: &[u8]) -> Result<ModelSpec, ModelError> {
    let u8_at = |i: usize| b.get(i).copied().ok_or(ModelError::Truncated("header"));
    let u16_at = |i: usize| rd_u16(b, i).ok_or(ModelError::Truncated("header"));
    let f32_at = |i: usize| rd_f32(b, i).ok_or(ModelError::Truncated("header"));
    let kind =
        ModelKind::from_code(u8_at(16)?).ok_or(ModelError::BadHeader("unknown model kind"))?;
    let flags = u8_at(19)?;
    if flags & !0b1111 != 0 {
        return Err(ModelError::BadHeader("unknown flag bits"));
    }
    if b.get(117..128).is_none_or(|r| r.iter().any(|&x| x != 0)) {
        return Err(ModelError::BadHeader("reserved header bytes are not zero"));
    }
    let sdli = if flags & 0b10 != 0 {
        Some(SdliParams {
            t_min: f32_at(60)?,
            t_max: f32_at(64)?,
            psi: f32_at(68)?,
            kappa: f32_at(72)?,
            eta: f32_at(76)?,
            inverted: flags & 0b100 != 0,
        })
    } else {
        let unused = b.get(60..80).zip(b.get(96..116));
        if flags & 0b100 != 0 || unused.is_none_or(|(f, q)| f.iter().chain(q).any(|&x| x != 0)) {
            return Err(ModelError::BadHeader(
                "SDLI fields set on a model without SDLI",
            ));
        }
        None
    };
    Ok(ModelSpec {
        kind,
        task: u8_at(17)?,
        weight_bits: u8_at(18)?,
        has_f32: flags & 1 != 0,
        has_finetuned: flags & 0b1000 != 0,
        obs_dim: u16_at(20)?,
        action_dim: u16_at(22)?,
        horizon: u16_at(24)?,
        k_steps: u16_at(26)?,
        k_finetune: u16_at(28)?,
        snn_t: u16_at(30)?,
        blocks: u16_at(32)?,
        time_dim: u16_at(34)?,
        time_hidden: u16_at(36)?,
        time_out: u16_at(38)?,
        cond_hidden: u16_at(40)?,
        cond_out: u16_at(42)?,
        hidden: u16_at(44)?,
        lif_beta: f32_at(48)?,
        lif_threshold: f32_at(52)?,
        ln_eps: f32_at(56)?,
        sdli,
        std_floor: f32_at(80)?,
    })
}

/// Writes the 96 header bytes of `spec` with `tensor_count` and `total` into `out`.
pub(crate) fn write_header(spec: &ModelSpec, tensor_count: usize, total: usize, out: &mut [u8]) {
    let mut put = |at: usize, bytes: &[u8]| {
        if let Some(dst) = out.get_mut(at..at + bytes.len()) {
            dst.copy_from_slice(bytes);
        }
    };
    put(0, &MAGIC);
    put(8, &version_for(spec).to_le_bytes());
    put(10, &(HEADER_LEN as u16).to_le_bytes());
    put(12, &(total as u32).to_le_bytes());
    let sdli = spec.sdli.unwrap_or(SdliParams {
        t_min: 0.0,
        t_max: 0.0,
        psi: 0.0,
        kappa: 0.0,
        eta: 0.0,
        inverted: false,
    });
    let flags = (u8::from(spec.has_finetuned) << 3)
        | u8::from(spec.has_f32)
        | (u8::from(spec.sdli.is_some()) << 1)
        | (u8::from(sdli.inverted) << 2);
    put(16, &[spec.kind.code(), spec.task, spec.weight_bits, flags]);
    let u16s = [
        spec.obs_dim,
        spec.action_dim,
        spec.horizon,
        spec.k_steps,
        spec.k_finetune,
        spec.snn_t,
        spec.blocks,
        spec.time_dim,
        spec.time_hidden,
        spec.time_out,
        spec.cond_hidden,
        spec.cond_out,
        spec.hidden,
        tensor_count as u16,
    ];
    for (i, v) in u16s.iter().enumerate() {
        put(20 + 2 * i, &v.to_le_bytes());
    }
    let f32s = [
        spec.lif_beta,
        spec.lif_threshold,
        spec.ln_eps,
        sdli.t_min,
        sdli.t_max,
        sdli.psi,
        sdli.kappa,
        sdli.eta,
        spec.std_floor,
    ];
    for (i, v) in f32s.iter().enumerate() {
        put(48 + 4 * i, &v.to_le_bytes());
    }
    let fx = FixedParams::of(spec);
    let i32s = [fx.beta, fx.threshold, fx.ln_eps.mant as i32];
    for (i, v) in i32s.iter().enumerate() {
        put(84 + 4 * i, &v.to_le_bytes());
    }
    let s = fx.sdli;
    let sdli_q = if spec.sdli.is_some() {
        [s.t_min, s.t_span, s.psi, s.inv_kappa, s.eta]
    } else {
        [0; 5]
    };
    for (i, v) in sdli_q.iter().enumerate() {
        put(96 + 4 * i, &v.to_le_bytes());
    }
    put(116, &[fx.ln_eps.frac as u8]);
    put(117, &[0; 11]);
}

/// Header constants of the fixed path, in Q8.24 unless named otherwise. Stored in the
/// header beside their f32 originals so the fixed path never converts a float.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FixedParams {
    /// LIF decay β.
    pub beta: i32,
    /// LIF threshold.
    pub threshold: i32,
    /// LayerNorm ε as a 32-bit mantissa and its fractional bits.
    pub ln_eps: LnEps,
    /// SDLI constants (zero without SDLI).
    pub sdli: SdliFixed,
}

/// SDLI constants in Q8.24.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SdliFixed {
    /// T_min.
    pub t_min: i32,
    /// T_max − T_min.
    pub t_span: i32,
    /// ψ.
    pub psi: i32,
    /// 1 / κ.
    pub inv_kappa: i32,
    /// η.
    pub eta: i32,
}

/// Rounds `v · 2^frac` to the nearest integer, saturating (the writer's conversion).
pub fn to_q(v: f64, frac: u32) -> i32 {
    let r = libm::round(v * libm::ldexp(1.0, frac.min(62) as i32));
    if r >= i32::MAX as f64 {
        i32::MAX
    } else if r <= i32::MIN as f64 {
        i32::MIN
    } else {
        r as i32
    }
}

/// `v` in Q16.16 (observation and action bounds, in raw units), saturating.
pub fn to_q16(v: f64) -> i32 {
    to_q(v, 16)
}

/// `v` in Q8.24 (every value inside the fixed path), saturating.
pub fn to_q24(v: f64) -> i32 {
    to_q(v, crate::fixed_math::FRAC)
}

impl FixedParams {
    /// The fixed-point constants of `spec` (computed by the writer, stored in the header).
    pub fn of(spec: &ModelSpec) -> Self {
        let sdli = spec.sdli.map_or(SdliFixed::default(), |s| SdliFixed {
            t_min: to_q24(f64::from(s.t_min)),
            t_span: to_q24(f64::from(s.t_max) - f64::from(s.t_min)),
            psi: to_q24(f64::from(s.psi)),
            inv_kappa: to_q24(1.0 / f64::from(s.kappa)),
            eta: to_q24(f64::from(s.eta)).max(1),
        });
        Self {
            beta: to_q24(f64::from(spec.lif_beta)),
            threshold: to_q24(f64::from(spec.lif_threshold)),
            ln_eps: LnEps::of(f64::from(spec.ln_eps)),
            sdli,
        }
    }

    pub(super) fn parse(b: &[u8]) -> Option<Self> {
        let i = |at| rd_u32(b, at).map(|v| v as i32);
        Some(Self {
            beta: i(84)?,
            threshold: i(88)?,
            ln_eps: LnEps {
                mant: rd_u32(b, 92)?,
                frac: u32::from(*b.get(116)?),
            },
            sdli: SdliFixed {
                t_min: i(96)?,
                t_span: i(100)?,
                psi: i(104)?,
                inv_kappa: i(108)?,
                eta: i(112)?,
            },
        })
    }
}

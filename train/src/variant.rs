//! Variants of an exported blob: the same network re-quantized to other weight bits
//! (from the f32 weights the blob carries) and/or with another SDLI gate strength ψ,
//! written through infer-core's own writer and header codec (`lsdppo sweep`). Not for
//! exporting a trainer's network (see [`crate::export`]).

use infer_core::{Model, set_sdli_psi, write_blob};

use crate::{Error, Result};

/// The blob `blob` with `weight_bits` (8, 16 or 32; `None`: its own) and SDLI gate strength
/// `psi` (`None`: its own). The bytes come back unchanged when both are the blob's own.
/// Errors: an invalid blob; other bits for a blob without f32 weights (its quantized
/// weights are all it has); a ψ for a model without SDLI; ψ outside [0, 1].
pub fn blob_variant(blob: &[u8], weight_bits: Option<u8>, psi: Option<f32>) -> Result<Vec<u8>> {
    let infer = |e: infer_core::ModelError| Error::Infer(e.to_string());
    let model = Model::from_bytes(blob).map_err(infer)?;
    let spec = *model.spec();
    let mut out = match weight_bits.filter(|b| *b != spec.weight_bits) {
        None => model.bytes().to_vec(),
        Some(bits) => {
            if !matches!(bits, 8 | 16 | 32) {
                return Err(Error::Config("weight bits must be 8, 16 or 32"));
            }
            let src = model.f32_source().ok_or_else(|| {
                Error::Spec(format!(
                    "the blob has no f32 weights (a flight blob), so it cannot be re-quantized from {} to {bits} bits; export it with f32 weights or sweep it at its own bits",
                    spec.weight_bits
                ))
            })?;
            let mut new = spec;
            new.weight_bits = bits;
            let len = infer_core::blob_len(&new).map_err(|e| Error::Spec(e.to_string()))?;
            let mut out = vec![0u8; len];
            write_blob(&new, &src, &mut out).map_err(|e| Error::Spec(e.to_string()))?;
            out
        }
    };
    if let Some(p) = psi {
        if !(0.0..=1.0).contains(&p) {
            return Err(Error::Config("SDLI psi must be in [0, 1]"));
        }
        if spec.sdli.is_none() {
            return Err(Error::Spec(
                "the model has no SDLI gate; psi applies only to SDLI models".into(),
            ));
        }
        set_sdli_psi(&mut out, p).map_err(infer)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::synthetic_blob;
    use infer_core::{ModelSpec, SdliParams};

    fn synthetic_blob_for_tests(s: &ModelSpec) -> Vec<u8> {
        synthetic_blob(s, 3).expect("blob")
    }

    fn spec(sdli: bool, f32s: bool, bits: u8) -> ModelSpec {
        let mut s = ModelSpec::cpu_default(9, 3);
        (s.hidden, s.cond_hidden, s.k_steps, s.k_finetune) = (32, 24, 8, 4);
        s.sdli = sdli.then_some(SdliParams::PAPER);
        s.has_f32 = f32s;
        s.weight_bits = bits;
        s
    }

    #[test]
    fn own_settings_and_a_requantization_round_trip_byte_for_byte() {
        let b16 = synthetic_blob_for_tests(&spec(true, true, 16));
        assert_eq!(blob_variant(&b16, None, None).unwrap(), b16);
        assert_eq!(blob_variant(&b16, Some(16), Some(0.2)).unwrap(), b16);
        let b8 = blob_variant(&b16, Some(8), None).unwrap();
        assert_eq!(Model::from_bytes(&b8).unwrap().spec().weight_bits, 8);
        assert_ne!(b8, b16);
        // The f32 weights are carried over unchanged, so going back gives the original.
        assert_eq!(blob_variant(&b8, Some(16), None).unwrap(), b16);
        let p = blob_variant(&b8, None, Some(0.05)).unwrap();
        let m = Model::from_bytes(&p).unwrap();
        assert_eq!(m.spec().sdli.unwrap().psi.to_bits(), 0.05f32.to_bits());
        assert_eq!(m.spec().weight_bits, 8);
    }

    #[test]
    fn impossible_variants_are_refused_with_the_reason() {
        let flight = synthetic_blob_for_tests(&spec(true, false, 16));
        let e = blob_variant(&flight, Some(8), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no f32 weights"), "{e}");
        // ψ needs no f32 weights.
        blob_variant(&flight, Some(16), Some(0.1)).expect("psi patch");
        let plain = synthetic_blob_for_tests(&spec(false, true, 16));
        let e = blob_variant(&plain, None, Some(0.1))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no SDLI"), "{e}");
        let e = blob_variant(&flight, None, Some(1.5))
            .unwrap_err()
            .to_string();
        assert!(e.contains("[0, 1]"), "{e}");
    }
}

//! What machine a benchmark ran on: the CPU model name and the widest SIMD level the
//! running process can use, for the `"cpu"` field of every `lsdppo bench … --json` line
//! and the first line of its text output. Benchmarks on different CPUs are not comparable
//! (one machine kind here has been an AVX2 EPYC and an AVX-512 Xeon), so every figure
//! carries this. Not for choosing kernels: the matrix crates dispatch on their own.

use serde_json::{Value, json};

/// The CPU a benchmark runs on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CpuInfo {
    /// Model name as the OS reports it (`/proc/cpuinfo` "model name"), or "unknown".
    pub model: String,
    /// Widest SIMD level usable here: "avx512f", "avx2+fma", "avx", "sse4.2", "neon" or
    /// "none".
    pub simd: &'static str,
    /// Logical CPUs available to this process.
    pub threads: usize,
}

impl CpuInfo {
    /// Reads the model name and detects the SIMD level at run time.
    pub fn detect() -> Self {
        let model = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|text| model_name(&text))
            .unwrap_or_else(|| "unknown".to_owned());
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self {
            model,
            simd: simd_level(),
            threads,
        }
    }

    /// `{"model", "simd", "threads"}` for bench JSON.
    pub fn json(&self) -> Value {
        json!({"model": self.model, "simd": self.simd, "threads": self.threads})
    }

    /// One line for the text output of a benchmark.
    pub fn line(&self) -> String {
        format!(
            "cpu: {} ({}, {} threads)",
            self.model, self.simd, self.threads
        )
    }
}

/// The first "model name" entry of a `/proc/cpuinfo` text.
fn model_name(cpuinfo: &str) -> Option<String> {
    cpuinfo.lines().find_map(|l| {
        let (key, value) = l.split_once(':')?;
        (key.trim() == "model name").then(|| value.trim().to_owned())
    })
}

#[cfg(target_arch = "x86_64")]
fn simd_level() -> &'static str {
    if is_x86_feature_detected!("avx512f") {
        "avx512f"
    } else if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
        "avx2+fma"
    } else if is_x86_feature_detected!("avx") {
        "avx"
    } else if is_x86_feature_detected!("sse4.2") {
        "sse4.2"
    } else {
        "none"
    }
}

#[cfg(target_arch = "aarch64")]
fn simd_level() -> &'static str {
    "neon"
}

#[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
fn simd_level() -> &'static str {
    "none"
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_model_name_is_read_from_cpuinfo_text() {
        let text = "processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC 7B13\nflags\t: fpu\n";
        assert_eq!(model_name(text).as_deref(), Some("AMD EPYC 7B13"));
        assert_eq!(model_name("processor : 0\n"), None);
    }

    #[test]
    fn detection_names_a_level_and_at_least_one_thread() {
        let cpu = CpuInfo::detect();
        assert!(!cpu.model.is_empty() && cpu.threads >= 1);
        assert!(
            ["avx512f", "avx2+fma", "avx", "sse4.2", "neon", "none"].contains(&cpu.simd),
            "{}",
            cpu.simd
        );
        let j = cpu.json();
        assert_eq!(j["simd"], cpu.simd);
    }
}

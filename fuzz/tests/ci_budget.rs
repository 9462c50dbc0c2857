//! The CI budget of the fuzzer: 10⁴ seeded cases per reader, none of which may panic or
//! misbehave, and the mutations must both pass and fail validation (a fuzzer whose cases
//! are all rejected at the checksum tests nothing). The documented 10⁶-case run is
//! `cargo run --release -p fuzz -- --cases 1000000`.

#[test]
fn ten_thousand_cases_per_reader_find_no_panic_and_reach_both_outcomes() {
    let out = std::env::temp_dir().join(format!("lsdppo-fuzz-ci-{}", std::process::id()));
    for target in fuzz::Target::ALL {
        let t = fuzz::run(target, 0, 10_000, &out, |_| {}).expect("run");
        assert_eq!(t.cases, 10_000);
        assert_eq!(
            (t.panicked, t.misbehaved),
            (0, 0),
            "{}: reproducers in {}",
            target.name(),
            out.display()
        );
        assert!(t.loaded > 0 && t.rejected > 0, "{}: {t:?}", target.name());
        assert_eq!(t.loaded + t.rejected, t.cases);
    }
}

//! Guards the workspace contracts that span crates: the crate set and the dependency
//! direction of the README crate map (docs/ARCHITECTURE.md).

use std::fs;

fn manifest(krate: &str) -> String {
    let path = tests::workspace_root().join(krate).join("Cargo.toml");
    fs::read_to_string(&path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()))
}

/// The names of our own crates a manifest lists under `[dependencies]`.
fn own_deps(krate: &str) -> Vec<&'static str> {
    let text = manifest(krate);
    let deps = text
        .split("[dependencies]")
        .nth(1)
        .map(|rest| rest.split("\n[").next().unwrap_or(""))
        .unwrap_or("");
    ["infer-core", "sim", "expert", "train", "report", "tools"]
        .into_iter()
        .filter(|name| {
            deps.lines().any(|l| {
                l.trim_start().starts_with(&format!("{name}."))
                    || l.trim_start().starts_with(&format!("{name} "))
            })
        })
        .collect()
}

#[test]
fn infer_core_depends_on_no_crate_of_ours() {
    assert_eq!(own_deps("infer-core"), Vec::<&str>::new());
}

#[test]
fn sim_depends_on_none_of_expert_train_tools() {
    assert_eq!(own_deps("sim"), Vec::<&str>::new());
}

#[test]
fn dependency_arrows_point_down_the_table() {
    assert_eq!(own_deps("expert"), vec!["sim"]);
    let train = own_deps("train");
    assert!(
        !train.contains(&"expert") && !train.contains(&"tools") && !train.contains(&"report"),
        "train depends on {train:?}"
    );
    let report = own_deps("report");
    assert!(
        !report.contains(&"expert") && !report.contains(&"tools"),
        "report depends on {report:?}"
    );
}

#[test]
fn the_c_abi_depends_on_infer_core_alone() {
    assert_eq!(own_deps("infer-core/ffi"), vec!["infer-core"]);
}

#[test]
fn task_names_are_the_five_of_the_paper() {
    assert_eq!(sim::TASK_NAMES, ["hatch", "stow", "cap", "panel", "drawer"]);
}

//! vendor/check.sh, the test command's guard on the vendored crates: the
//! tree's vendor/ is each published crate plus its patch, and a copy changed
//! behind the patch's back (a patched file, an unpatched one, a file added)
//! fails, naming each file.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn vendor_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../vendor")
}

fn check(vendor: &Path) -> Output {
    Command::new("bash")
        .arg(vendor_dir().join("check.sh"))
        .arg(vendor)
        .output()
        .expect("bash runs vendor/check.sh")
}

#[test]
fn the_vendored_crates_are_the_published_ones_plus_their_patches() {
    let out = check(&vendor_dir());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for crate_name in ["rustdds 0.15.1", "ros2-client 0.12.1", "candle-core 0.11.1"] {
        assert!(
            stdout.contains(&format!("vendor: {crate_name} = the published crate")),
            "{stdout}"
        );
    }
}

#[test]
fn a_vendored_file_changed_without_its_patch_fails_the_check_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let copy = dir.path().join("vendor");
    let status = Command::new("cp")
        .arg("-r")
        .arg(vendor_dir())
        .arg(&copy)
        .status()
        .unwrap();
    assert!(status.success());
    // An unpatched file edited, a new file, and a patched line changed.
    let append = |path: &str, text: &str| {
        let path = copy.join(path);
        let old = std::fs::read_to_string(&path).unwrap_or_default();
        std::fs::write(&path, old + text).unwrap();
    };
    append("rustdds/src/lib.rs", "// an edit\n");
    append("rustdds/src/extra.rs", "// a new file\n");
    let qos = copy.join("ros2-client/src/builtin_topics.rs");
    let text = std::fs::read_to_string(&qos).unwrap();
    assert!(text.contains("depth: 1000"), "the patched QoS line moved");
    std::fs::write(&qos, text.replace("depth: 1000", "depth: 999")).unwrap();

    let out = check(&copy);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    for named in [
        "changed: src/lib.rs",
        "not in the published crate: src/extra.rs",
        "vendor/ros2-client is not ros2-client 0.12.1 plus vendor/ros2-client.patch",
        "run vendor/refresh.sh",
    ] {
        assert!(stderr.contains(named), "no {named:?} in:\n{stderr}");
    }
}

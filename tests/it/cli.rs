//! The `bayesdepth` binary end to end.

use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bayesdepth"))
}

fn fixture(name: &str) -> String {
    format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn inspect_describes_the_tiny_model() {
    let out = bin()
        .args(["inspect", &fixture("tiny.safetensors")])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    for want in [
        "[8, 8, 16, 32, 40]",
        "[6, 8, 12, 24, 40]",
        "64x96",
        "CEnc p = 0.3",
        "site 16: enc.layer4.1.conv2",
        "166334 per member",
    ] {
        assert!(text.contains(want), "`{want}` missing from:\n{text}");
    }
}

#[test]
fn inspect_refuses_a_broken_file_with_one_line_and_a_non_zero_exit() {
    let dir = std::env::temp_dir().join(format!("bayesdepth-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("broken.safetensors");
    std::fs::write(&path, b"\x10\x00\x00\x00\x00\x00\x00\x00{\"a\": 1}").unwrap();
    let out = bin()
        .args(["inspect", path.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(lines[0].contains("broken.safetensors"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

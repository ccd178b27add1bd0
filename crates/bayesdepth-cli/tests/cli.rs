//! The `bayesdepth` binary end to end.

use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bayesdepth"))
}

fn fixture(name: &str) -> String {
    format!("{}/../../tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn inspect_describes_the_tiny_model() {
    let out = bin()
        .args(["inspect", &fixture("tiny.safetensors")])
        .output()
        .unwrap();
    assert_success(&out);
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

/// Fails with the command's stderr unless it exited successfully.
fn assert_success(out: &std::process::Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("bayesdepth-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn dataset() -> String {
    fixture("dataset")
}

/// Runs the binary; with no adapter and without BAYESDEPTH_REQUIRE_GPU, says so and gives None.
fn run_gpu(args: &[&str]) -> Option<std::process::Output> {
    let out = bin().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    if !out.status.success()
        && err.contains("no gpu adapter")
        && std::env::var("BAYESDEPTH_REQUIRE_GPU").as_deref() != Ok("1")
    {
        eprintln!("!!! GPU TEST SKIPPED: {err}");
        return None;
    }
    Some(out)
}

#[test]
fn predict_writes_every_output_with_the_shipped_model() {
    let out_dir = temp_dir("predict");
    let img = format!("{}/rgb/000001.png", dataset());
    let Some(out) = run_gpu(&[
        "predict",
        &img,
        "--passes",
        "3",
        "--ply",
        "--out",
        out_dir.to_str().unwrap(),
        "--json",
        out_dir.join("s.json").to_str().unwrap(),
    ]) else {
        return;
    };
    assert_success(&out);
    for f in [
        "000001_depth.png",
        "000001_depth.npy",
        "000001_epistemic.npy",
        "000001_aleatoric.npy",
        "000001_total.npy",
        "000001_depth_color.png",
        "000001_uncertainty_color.png",
        "000001.ply",
        "s.json",
    ] {
        assert!(out_dir.join(f).exists(), "{f} missing");
    }
    let depth = image::open(out_dir.join("000001_depth.png")).unwrap();
    assert_eq!((depth.width(), depth.height()), (160, 120));
    assert!(
        matches!(depth, image::DynamicImage::ImageLuma16(_)),
        "depth PNG must be 16-bit"
    );
    let npy = bayesdepth_eval::io::npy::read_f32(out_dir.join("000001_total.npy")).unwrap();
    assert_eq!(npy.shape, vec![120, 160]);
    assert!(npy.data.iter().all(|v| v.is_finite() && *v > 0.0));
    let color = std::fs::read(out_dir.join("000001_uncertainty_color.png")).unwrap();
    let text = String::from_utf8_lossy(&color);
    assert!(
        text.contains("bayesdepth.min") && text.contains("bayesdepth.max"),
        "value range missing from the PNG text chunks"
    );
    let ply = std::fs::read(out_dir.join("000001.ply")).unwrap();
    assert!(String::from_utf8_lossy(&ply[..300]).contains("element vertex 19200"));
    assert!(!std::fs::read_dir(&out_dir).unwrap().any(|e| e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .ends_with(".partial")));
}

#[test]
fn predict_refuses_an_unreadable_image_and_writes_nothing() {
    let out_dir = temp_dir("predict-bad");
    let bad = out_dir.join("broken.png");
    std::fs::write(&bad, b"not a png").unwrap();
    let good = format!("{}/rgb/000000.png", dataset());
    let target = out_dir.join("out");
    let out = bin()
        .args([
            "predict",
            &good,
            bad.to_str().unwrap(),
            "--out",
            target.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("broken.png"), "{err}");
    assert!(
        !target.exists(),
        "nothing may be written when an input is unreadable"
    );
    let out = bin()
        .args(["predict", &good, "--passes", "0"])
        .output()
        .unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("got 0"));
}

#[test]
fn eval_prints_the_table_and_writes_json_and_plots() {
    let dir = temp_dir("eval");
    let json = dir.join("eval.json");
    let plots = dir.join("plots");
    let Some(out) = run_gpu(&[
        "eval",
        "--data",
        &dataset(),
        "--passes",
        "1,2",
        "--json",
        json.to_str().unwrap(),
        "--plots",
        plots.to_str().unwrap(),
    ]) else {
        return;
    };
    assert_success(&out);
    let table = String::from_utf8(out.stdout).unwrap();
    assert!(table.starts_with("Model"), "{table}");
    for col in ["Abs Rel", "Sq Rel", "RMSE log", "d<1.25^3", "AUCE", "AUSE"] {
        assert!(table.contains(col), "{col} missing:\n{table}");
    }
    let (spearman, rows): (Vec<&str>, Vec<&str>) =
        table.lines().partition(|l| l.contains("Spearman"));
    assert_eq!(rows.len(), 3, "a header and one row per M:\n{table}");
    assert_eq!(spearman.len(), 2, "one Spearman line per M:\n{table}");
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(doc["rows"].as_array().unwrap().len(), 2);
    assert_eq!(
        doc["rows"][0]["uncertainty"]["coverage"]
            .as_array()
            .unwrap()
            .len(),
        99
    );
    for f in ["calibration.png", "sparsification.png", "metrics_vs_m.png"] {
        assert!(plots.join(f).exists(), "{f} missing");
    }
}

#[test]
fn icp_reports_every_percentile() {
    let dir = temp_dir("icp");
    let json = dir.join("icp.json");
    let Some(out) = run_gpu(&[
        "icp",
        "--data",
        &dataset(),
        "--passes",
        "2",
        "--percentiles",
        "0.5,1",
        "--json",
        json.to_str().unwrap(),
    ]) else {
        return;
    };
    assert_success(&out);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("RMSE t [m]") && text.contains("0.50") && text.contains("1.00"),
        "{text}"
    );
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let rows = doc["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for r in rows {
        let counted = r["used"].as_u64().unwrap()
            + r["too_few_points"].as_u64().unwrap()
            + r["not_converged"].as_u64().unwrap();
        assert_eq!(
            counted,
            r["pairs"].as_u64().unwrap(),
            "every pair is used or reported"
        );
    }
    // The oracle runs on ground-truth depth.
    let Some(out) = run_gpu(&[
        "icp",
        "--data",
        &dataset(),
        "--passes",
        "1",
        "--oracle",
        "--percentiles",
        "1",
    ]) else {
        return;
    };
    assert!(
        out.status.success() && String::from_utf8_lossy(&out.stdout).contains("ground truth depth")
    );
}

#[test]
fn a_closed_stdout_ends_quietly_without_a_panic() {
    use std::process::Stdio;
    let mut child = bin()
        .args(["inspect", &fixture("tiny.safetensors")])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // the reader goes away, as with `| head -n 0`
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
}

/// `BAYESDEPTH_CONV_PATH` forces a conv path on the device the binary creates (`info` lists
/// the path every conv of the shipped model gets), and a name that is no path is an error
/// that names the variable and the choices.
#[test]
fn the_conv_path_can_be_forced_from_the_environment() {
    let dir = temp_dir("conv-path");
    let json = dir.join("info.json");
    let out = bin()
        .env("BAYESDEPTH_CONV_PATH", "tiled")
        .args(["info", "--json", json.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    if !out.status.success()
        && err.contains("no gpu adapter")
        && std::env::var("BAYESDEPTH_REQUIRE_GPU").as_deref() != Ok("1")
    {
        eprintln!("!!! GPU TEST SKIPPED: {err}");
        return;
    }
    assert_success(&out);
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(info["conv_path"], "Tiled");
    let convs = info["convs"].as_array().unwrap();
    assert!(convs.len() >= 20, "{info}");
    for conv in convs {
        let layout = &conv["layout"];
        assert_eq!(layout["path"], "Tiled", "{conv}");
        let lanes = layout["lanes"].as_u64().unwrap();
        assert!([64, 128, 256].contains(&lanes), "{conv}");
    }

    let out = bin()
        .env("BAYESDEPTH_CONV_PATH", "sideways")
        .arg("info")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    for want in [
        "BAYESDEPTH_CONV_PATH",
        "sideways",
        "per-lane, subgroup, tiled",
    ] {
        assert!(err.contains(want), "`{want}` missing from: {err}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--batch 0` is refused before anything runs, naming the flag.
#[test]
fn a_batch_of_zero_is_refused() {
    let out = bin()
        .args(["predict", "--batch", "0", "--passes", "4", "x.png"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--batch") && err.contains('0'), "{err}");
}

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

/// Every cause in an error line is said once: the file's name once, the system's reason once
/// (an error's message and its source used to repeat each other, and the CLI's context the
/// library's name of the file).
#[test]
fn each_cause_of_an_error_is_printed_once() {
    let dir = temp_dir("causes");
    let missing = dir.join("missing_file.safetensors");
    let missing_image = dir.join("missing_image.png");
    let shape = dir.join("shape.safetensors");
    // tiny.safetensors with one tensor's shape announced wrong is hard to write by hand; a
    // header that safetensors refuses serves as the weight-format case.
    std::fs::write(&shape, b"\x10\x00\x00\x00\x00\x00\x00\x00{\"a\": 1}").unwrap();
    let cases: Vec<(Vec<String>, String, Option<&str>)> = vec![
        (
            vec!["inspect".into(), missing.display().to_string()],
            "missing_file.safetensors".into(),
            Some("(os error 2)"),
        ),
        (
            vec!["inspect".into(), shape.display().to_string()],
            "shape.safetensors".into(),
            None,
        ),
        (
            vec![
                "predict".into(),
                "--model".into(),
                missing.display().to_string(),
                fixture("dataset/rgb/000000.png"),
            ],
            "missing_file.safetensors".into(),
            Some("(os error 2)"),
        ),
    ];
    for (args, name, reason) in cases {
        let out = bin().args(&args).output().unwrap();
        assert!(!out.status.success(), "{args:?}");
        let errors = error_lines(&out.stderr);
        assert_eq!(errors.len(), 1, "{args:?}: {errors:?}");
        assert_eq!(errors[0].matches(&name).count(), 1, "{errors:?}");
        if let Some(reason) = reason {
            assert_eq!(errors[0].matches(reason).count(), 1, "{errors:?}");
        }
    }
    // Reading an image happens after the GPU is opened.
    let Some(out) = run_gpu(&[
        "predict",
        missing_image.to_str().unwrap(),
        "--passes",
        "1",
        "--out",
        dir.join("out").to_str().unwrap(),
    ]) else {
        return;
    };
    let errors = error_lines(&out.stderr);
    assert!(!errors.is_empty(), "a missing image must fail the run");
    assert_eq!(
        errors[0].matches("missing_image.png").count(),
        1,
        "{errors:?}"
    );
    assert_eq!(errors[0].matches("(os error 2)").count(), 1, "{errors:?}");
}

/// `bench` says what its numbers ran on: the driver, the host CPU's model and ISA level, and
/// on a CPU adapter the FMA throughput of an in-tree probe kernel measured in the same run
/// (its value is not asserted: only that it was measured).
#[test]
fn bench_names_its_machine_and_measures_the_fma_probe() {
    let dir = temp_dir("bench");
    let json = dir.join("bench.json");
    let Some(out) = run_gpu(&[
        "bench",
        "--passes",
        "1",
        "--runs",
        "1",
        "--probe",
        "--json",
        json.to_str().unwrap(),
    ]) else {
        return;
    };
    assert_success(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    for line in ["driver:", "host cpu:", "fma probe:"] {
        assert!(text.contains(line), "`{line}` missing from:\n{text}");
    }
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(
        !doc["host_cpu"]["model"].as_str().unwrap().is_empty(),
        "{doc}"
    );
    assert!(
        !doc["host_cpu"]["isa"].as_str().unwrap().is_empty(),
        "{doc}"
    );
    assert!(!doc["driver"].as_str().unwrap().trim().is_empty(), "{doc}");
    let fma = doc["fma_probe_gflops"].as_f64().unwrap();
    assert!(fma.is_finite() && fma > 0.0, "{doc}");
}

/// `bench --profile` times a Winograd conv's three stages as lines of their own after the
/// conv's, which sums them; the GEMM's line counts its own multiply-adds (fewer than the
/// direct conv's on a layer of some size: that is the point of it; not on a grid of one tile
/// padded to four), the transforms none. The time before each line (since the timed kernel
/// before it ended) is a time, none before the first, and a conv's sums its stages'.
#[test]
fn the_profile_times_each_winograd_stage() {
    let dir = temp_dir("profile-stages");
    let json = dir.join("bench.json");
    let Some(out) = gpu_output(bin().env("BAYESDEPTH_WINOGRAD", "f4").args([
        "bench",
        "--passes",
        "1",
        "--runs",
        "1",
        "--profile",
        "--json",
        json.to_str().unwrap(),
    ])) else {
        return;
    };
    assert_success(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("\n  gemm "), "{text}");
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let lines = doc["profile"].as_array().unwrap();
    assert!(text.contains("ms between them"), "{text}");
    let before = |l: &serde_json::Value| l["before_s"].as_f64().unwrap();
    assert_eq!(before(&lines[0]), 0.0, "{}", lines[0]);
    for line in lines {
        assert!(before(line).is_finite() && before(line) >= 0.0, "{line}");
    }
    let (mut convs, mut fewer) = (0, 0);
    for (i, line) in lines.iter().enumerate() {
        if !line["stage"].is_null() || lines.get(i + 1).is_none_or(|l| l["stage"].is_null()) {
            continue;
        }
        let stages = &lines[i + 1..i + 4];
        let names: Vec<&str> = stages
            .iter()
            .map(|s| s["stage"].as_str().unwrap())
            .collect();
        assert_eq!(
            names,
            ["input transform", "gemm", "output transform"],
            "{line}"
        );
        let sum: f64 = stages.iter().map(|s| s["seconds"].as_f64().unwrap()).sum();
        let seconds = line["seconds"].as_f64().unwrap();
        assert!(
            (sum - seconds).abs() <= 1e-9 * seconds.max(1.0),
            "{sum} against {seconds}"
        );
        let waits: f64 = stages.iter().map(before).sum();
        assert!(
            (waits - before(line)).abs() <= 1e-9 * waits.max(1.0),
            "{waits} against {line}"
        );
        assert!(stages.iter().all(|s| s["label"] == line["label"]), "{line}");
        let flops = |s: &serde_json::Value| s["flops"].as_u64().unwrap();
        assert!(flops(&stages[1]) > 0, "{line}");
        fewer += usize::from(flops(&stages[1]) < flops(line));
        assert_eq!(flops(&stages[0]) + flops(&stages[2]), 0, "{line}");
        convs += 1;
    }
    assert!(convs >= 10, "{convs} Winograd convs in:\n{text}");
    assert!(
        fewer >= convs / 2,
        "{fewer} of {convs} GEMMs with fewer FLOPs"
    );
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
    gpu_output(bin().args(args))
}

/// Runs `cmd` as [`run_gpu`] does.
fn gpu_output(cmd: &mut Command) -> Option<std::process::Output> {
    let out = cmd.output().unwrap();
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

/// What `info --json` writes with the variables `env` set (it must succeed), or None where
/// the test is skipped (no adapter, BAYESDEPTH_REQUIRE_GPU unset).
fn info_json(name: &str, env: &[(&str, &str)]) -> Option<serde_json::Value> {
    let dir = temp_dir(name);
    let json = dir.join("info.json");
    let out = gpu_output(bin().envs(env.iter().copied()).args([
        "info",
        "--json",
        json.to_str().unwrap(),
    ]));
    let info = out.map(|out| {
        assert_success(&out);
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
    });
    std::fs::remove_dir_all(&dir).unwrap();
    info
}

/// `info` with `var` set to `value` fails before it opens a device, with an error that names
/// the variable, the value and each of `wants` (the choices).
fn assert_variable_refused(var: &str, value: &str, wants: &[&str]) {
    let out = bin().env(var, value).arg("info").output().unwrap();
    assert!(!out.status.success(), "{var}={value} was taken");
    let err = String::from_utf8_lossy(&out.stderr);
    for want in [var, value].iter().chain(wants) {
        assert!(err.contains(want), "`{want}` missing from: {err}");
    }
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

/// The `error:` lines of a run (Mesa's XDG_RUNTIME_DIR complaint on lavapipe aside).
fn error_lines(stderr: &[u8]) -> Vec<String> {
    String::from_utf8_lossy(stderr)
        .lines()
        .filter(|l| l.starts_with("error:") && !l.contains("XDG_RUNTIME_DIR"))
        .map(str::to_string)
        .collect()
}

/// Like a batch tool: a corrupt file between two good ones costs only itself. The good ones
/// are written, the bad one gets one line on stderr (its cause said once) and an entry in the
/// JSON summary, and the exit status is non-zero. A run where no image can be read writes
/// nothing at all.
#[test]
fn a_corrupt_file_in_a_batch_fails_alone() {
    let out_dir = temp_dir("predict-bad");
    let bad = out_dir.join("broken.png");
    std::fs::write(&bad, b"not a png").unwrap();
    let good = |n: u32| format!("{}/rgb/{n:06}.png", dataset());
    let target = out_dir.join("out");
    let json = out_dir.join("summary.json");
    let Some(out) = run_gpu(&[
        "predict",
        &good(0),
        bad.to_str().unwrap(),
        &good(2),
        "--passes",
        "2",
        "--out",
        target.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]) else {
        return;
    };
    assert!(!out.status.success(), "a failed image must fail the run");
    let errors = error_lines(&out.stderr);
    assert_eq!(errors.len(), 2, "{errors:?}");
    assert!(errors[0].contains("broken.png"), "{errors:?}");
    assert_eq!(
        errors[0].matches("Invalid PNG signature").count(),
        1,
        "the cause once: {errors:?}"
    );
    assert!(errors[1].contains("1 of 3 image(s) failed"), "{errors:?}");
    for stem in ["000000", "000002"] {
        assert!(
            target.join(format!("{stem}_depth.npy")).exists(),
            "{stem} missing"
        );
    }
    assert!(!std::fs::read_dir(&target).unwrap().any(|e| e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .starts_with("broken")));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(summary["images"].as_array().unwrap().len(), 2);
    let failures = summary["failures"].as_array().unwrap();
    assert_eq!(failures.len(), 1);
    assert!(failures[0]["image"]
        .as_str()
        .unwrap()
        .ends_with("broken.png"));

    let nothing = out_dir.join("nothing");
    let out = bin()
        .args([
            "predict",
            bad.to_str().unwrap(),
            "--out",
            nothing.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        !nothing.exists(),
        "nothing may be written when no image can be read"
    );
    let out = bin()
        .args(["predict", &good(0), "--passes", "0"])
        .output()
        .unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("got 0"));
    std::fs::remove_dir_all(&out_dir).unwrap();
}

/// Writes a 40x24 JPEG stored landscape, red on its left half and blue on its right, whose
/// EXIF orientation (6) says to turn it 90 degrees clockwise for viewing: an APP1 Exif
/// segment with a one-entry TIFF IFD, inserted after the start-of-image marker of the JPEG the
/// image crate encodes. Upright it is 24x40, red on top.
fn write_exif_rotated_jpeg(path: &std::path::Path) {
    let stored = image::RgbImage::from_fn(40, 24, |x, _| {
        if x < 20 {
            image::Rgb([230, 20, 20])
        } else {
            image::Rgb([20, 20, 230])
        }
    });
    let mut jpeg = Vec::new();
    image::DynamicImage::ImageRgb8(stored)
        .write_to(
            &mut std::io::Cursor::new(&mut jpeg),
            image::ImageFormat::Jpeg,
        )
        .unwrap();
    // TIFF, little endian: header, IFD at 8 with 1 entry (0x0112 Orientation, SHORT, 1, 6).
    let mut tiff = b"II*\0".to_vec();
    tiff.extend_from_slice(&8u32.to_le_bytes());
    tiff.extend_from_slice(&1u16.to_le_bytes());
    tiff.extend_from_slice(&0x0112u16.to_le_bytes());
    tiff.extend_from_slice(&3u16.to_le_bytes());
    tiff.extend_from_slice(&1u32.to_le_bytes());
    tiff.extend_from_slice(&6u16.to_le_bytes());
    tiff.extend_from_slice(&[0, 0]);
    tiff.extend_from_slice(&0u32.to_le_bytes());
    let payload = [b"Exif\0\0".as_slice(), &tiff].concat();
    let mut app1 = vec![0xFF, 0xE1];
    app1.extend_from_slice(&((payload.len() + 2) as u16).to_be_bytes());
    app1.extend_from_slice(&payload);
    assert_eq!(&jpeg[..2], &[0xFF, 0xD8]);
    let file = [&jpeg[..2], app1.as_slice(), &jpeg[2..]].concat();
    std::fs::write(path, file).unwrap();
}

/// `predict PATH --passes 2 --out OUT_DIR` (None where there is no adapter, as `run_gpu`).
fn predict_two_passes(
    path: &std::path::Path,
    out_dir: &std::path::Path,
) -> Option<std::process::Output> {
    run_gpu(&[
        "predict",
        path.to_str().unwrap(),
        "--passes",
        "2",
        "--out",
        out_dir.to_str().unwrap(),
    ])
}

/// A phone photo's EXIF rotation is applied when decoding: the image is read upright and its
/// outputs have the upright size.
#[test]
fn an_exif_rotated_jpeg_is_predicted_upright() {
    let dir = temp_dir("exif");
    let path = dir.join("portrait.jpg");
    write_exif_rotated_jpeg(&path);
    let img = bayesdepth_eval::io::read_rgb(&path).unwrap();
    assert_eq!((img.width, img.height), (24, 40), "upright size");
    let at = |x: u32, y: u32| {
        let i = 3 * (y * img.width + x) as usize;
        [img.data[i], img.data[i + 1], img.data[i + 2]]
    };
    let (top, bottom) = (at(12, 5), at(12, 34));
    assert!(top[0] > 150 && top[2] < 100, "top must be red, got {top:?}");
    assert!(
        bottom[2] > 150 && bottom[0] < 100,
        "bottom must be blue, got {bottom:?}"
    );
    let out_dir = dir.join("out");
    let Some(out) = predict_two_passes(&path, &out_dir) else {
        return;
    };
    assert_success(&out);
    let depth = bayesdepth_eval::io::npy::read_f32(out_dir.join("portrait_depth.npy")).unwrap();
    assert_eq!(
        depth.shape,
        vec![40, 24],
        "outputs at the upright size (rows, columns)"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The vertices of a bayesdepth PLY: (xyz, rgb, total variance).
fn read_ply(path: &std::path::Path) -> Vec<([f32; 3], [u8; 3], f32)> {
    let bytes = std::fs::read(path).unwrap();
    let end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .expect("a PLY header")
        + 11;
    let header = String::from_utf8_lossy(&bytes[..end]);
    for want in [
        "property uchar red",
        "property uchar green",
        "property uchar blue",
    ] {
        assert!(header.contains(want), "`{want}` missing from:\n{header}");
    }
    let count: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .unwrap()
        .parse()
        .unwrap();
    let body = &bytes[end..];
    assert_eq!(body.len(), count * 19, "19 bytes per vertex");
    body.chunks(19)
        .map(|r| {
            let f = |i: usize| f32::from_le_bytes(r[i..i + 4].try_into().unwrap());
            ([f(0), f(4), f(8)], [r[12], r[13], r[14]], f(15))
        })
        .collect()
}

/// `--ply` writes each point with its input pixel's colour, and `--ply-keep 0.9` keeps the
/// 90% of the points with the lowest total variance.
#[test]
fn the_point_cloud_has_colours_and_keeps_the_least_uncertain() {
    let out_dir = temp_dir("ply");
    let img_path = format!("{}/rgb/000001.png", dataset());
    let run = |keep: &str, dir: &str| {
        run_gpu(&[
            "predict",
            &img_path,
            "--passes",
            "3",
            "--ply",
            "--ply-keep",
            keep,
            "--out",
            out_dir.join(dir).to_str().unwrap(),
        ])
    };
    let Some(out) = run("1", "all") else { return };
    assert_success(&out);
    let input = bayesdepth_eval::io::read_rgb(&img_path).unwrap();
    let all = read_ply(&out_dir.join("all/000001.ply"));
    assert_eq!(all.len(), 160 * 120, "every pixel has a valid depth here");
    for i in [0usize, 7777, 19199] {
        assert_eq!(
            all[i].1,
            [
                input.data[3 * i],
                input.data[3 * i + 1],
                input.data[3 * i + 2]
            ],
            "pixel {i}"
        );
    }
    let out = run("0.9", "kept").unwrap();
    assert_success(&out);
    let kept = read_ply(&out_dir.join("kept/000001.ply"));
    assert_eq!(kept.len(), 17280, "90% of 19200 points");
    let mut variances: Vec<f32> =
        bayesdepth_eval::io::npy::read_f32(out_dir.join("kept/000001_total.npy"))
            .unwrap()
            .data;
    variances.sort_by(f32::total_cmp);
    let threshold = variances[17279];
    assert!(
        kept.iter().all(|p| p.2 <= threshold),
        "a kept point is more uncertain than a dropped one"
    );
    let out = bin()
        .args(["predict", &img_path, "--ply", "--ply-keep", "0"])
        .output()
        .unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("0 < q <= 1"));
    std::fs::remove_dir_all(&out_dir).unwrap();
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
fn an_ensemble_can_be_cut_to_its_first_members() {
    let ensemble = format!(
        "{}/../../models/ensemble.safetensors",
        env!("CARGO_MANIFEST_DIR")
    );
    let eval = |members: &str| {
        run_gpu(&[
            "eval",
            "--data",
            &dataset(),
            "--model",
            &ensemble,
            "--members",
            members,
            "--passes",
            "1",
        ])
    };
    let Some(two) = eval("2") else {
        return;
    };
    assert_success(&two);
    let table = String::from_utf8(two.stdout).unwrap();
    let row = table.lines().nth(1).unwrap_or_default();
    let cells: Vec<&str> = row.split_whitespace().collect();
    assert_eq!(cells[..2], ["ensemble(2)", "2"], "{table}");
    let four = eval("4").unwrap();
    assert!(!four.status.success());
    let err = String::from_utf8_lossy(&four.stderr);
    assert!(
        err.contains("`--members 4`") && err.contains("3 member(s)"),
        "{err}"
    );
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
/// the path every conv of the shipped model gets), `BAYESDEPTH_REGISTER_TILE` the tiled path's
/// register tile, and a name that is no path is an error that names the variable and the
/// choices.
#[test]
fn the_conv_path_can_be_forced_from_the_environment() {
    let env = [
        ("BAYESDEPTH_CONV_PATH", "tiled"),
        ("BAYESDEPTH_REGISTER_TILE", "8x4"),
    ];
    let Some(info) = info_json("conv-path", &env) else {
        return;
    };
    assert_eq!(info["conv_path"], "Tiled");
    // It says why: forced, not chosen from the device.
    let why = info["conv_reason"].as_str().unwrap();
    assert!(why.contains("asked for"), "{why}");
    let convs = info["convs"].as_array().unwrap();
    assert!(convs.len() >= 20, "{info}");
    for conv in convs {
        let layout = &conv["layout"];
        assert_eq!(layout["path"], "Tiled", "{conv}");
        // 8 pixels of 4 channels a lane: blocks of 128 pixels, 16 lanes along them.
        let lanes = layout["lanes"].as_u64().unwrap();
        assert!([64, 128, 256].contains(&lanes), "{conv}");
        assert_eq!(layout["channels_per_lane"], 4, "{conv}");
        assert_eq!(layout["tile"], 128, "{conv}");
    }
    assert_variable_refused(
        "BAYESDEPTH_CONV_PATH",
        "sideways",
        &["per-lane, subgroup, tiled"],
    );
}

/// `BAYESDEPTH_CONV_PIXELS` sets the output pixels a lane of the direct paths computes
/// (`info` reports it, and no conv's workgroup computes more than twice as many, the most a
/// layer of 2 channels a lane gets), and a count it does not take is an error that names the
/// variable.
#[test]
fn the_pixels_a_lane_can_be_forced_from_the_environment() {
    let env = [
        ("BAYESDEPTH_CONV_PATH", "per-lane"),
        ("BAYESDEPTH_CONV_PIXELS", "32"),
    ];
    let Some(info) = info_json("conv-pixels", &env) else {
        return;
    };
    assert_eq!(info["conv_geometry"]["pixels"], 32, "{info}");
    let convs = info["convs"].as_array().unwrap();
    assert!(convs.len() >= 20, "{info}");
    // Twice the pixels at most (layers of 2 channels a lane), or the device's factor for a
    // conv of one channel a lane (ConvGeometry::one_channel_pixels: 4 on Mesa 22), a knob of
    // its own that forcing the pixels leaves.
    let one_channel = info["conv_geometry"]["one_channel_pixels"]
        .as_u64()
        .unwrap();
    for conv in convs {
        let layout = &conv["layout"];
        let pixels = layout["tile"].as_u64().unwrap() * layout["rows"].as_u64().unwrap();
        let most = if layout["channels_per_lane"] == 1 {
            32 * one_channel.max(2)
        } else {
            64
        };
        assert!(pixels <= most, "{conv}");
    }
    assert_variable_refused("BAYESDEPTH_CONV_PIXELS", "24", &["16, 32, 64"]);
}

/// `BAYESDEPTH_PHILOX=portable` keeps the generator in 32-bit words (`info` says which one
/// the device runs), and another value is an error that names the variable.
#[test]
fn the_portable_philox_can_be_asked_for_from_the_environment() {
    let Some(own) = info_json("philox", &[]) else {
        return;
    };
    assert_eq!(own["philox_int64"], own["profile"]["shader_int64"], "{own}");
    let portable = info_json("philox", &[("BAYESDEPTH_PHILOX", "portable")])
        .expect("the adapter of the run before");
    assert_eq!(portable["philox_int64"], false, "{portable}");
    assert_variable_refused("BAYESDEPTH_PHILOX", "fast", &["portable"]);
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

/// A 48-megapixel photo (8000x6000 JPEG, made here) predicts with the built-in model and its
/// outputs have its size: its four output planes (768 MB) pass WebGPU's 128 MiB binding limit,
/// so the predictor resizes on the host. The slowest CLI test (it writes about 1 GB).
#[test]
fn a_48_megapixel_photo_predicts_at_its_size() {
    let dir = temp_dir("48mp");
    let path = dir.join("photo.jpg");
    let photo = image::RgbImage::from_fn(8000, 6000, |x, y| {
        image::Rgb([
            (x / 40 % 256) as u8,
            (y / 30 % 256) as u8,
            ((x + y) / 70 % 256) as u8,
        ])
    });
    photo.save(&path).unwrap();
    drop(photo);
    let out_dir = dir.join("out");
    let Some(out) = predict_two_passes(&path, &out_dir) else {
        return;
    };
    assert_success(&out);
    let depth = image::ImageReader::open(out_dir.join("photo_depth.png"))
        .unwrap()
        .into_dimensions()
        .unwrap();
    assert_eq!(depth, (8000, 6000));
    let total = bayesdepth_eval::io::npy::read_f32(out_dir.join("photo_total.npy")).unwrap();
    assert_eq!(total.shape, vec![6000, 8000]);
    assert!(total.data.iter().all(|v| v.is_finite() && *v > 0.0));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Ctrl-C (SIGINT) stops a long prediction after its current submission of passes: the run
/// ends with an error that says so, and nothing of the unfinished image, not even a
/// temporary file, is left in the output folder.
#[cfg(unix)]
#[test]
fn ctrl_c_stops_a_long_prediction_and_writes_nothing() {
    if run_gpu(&["info"]).is_none() {
        return;
    }
    let dir = temp_dir("ctrl-c");
    let out_dir = dir.join("out");
    let img = format!("{}/rgb/000001.png", dataset());
    let child = bin()
        .args([
            "predict",
            &img,
            "--passes",
            "100000",
            "--out",
            out_dir.to_str().unwrap(),
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Long enough for the handler to be installed and passes to be running.
    std::thread::sleep(std::time::Duration::from_secs(6));
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let start = std::time::Instant::now();
    let out = child.wait_with_output().unwrap();
    assert!(!out.status.success(), "an interrupted run must fail");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("interrupted"), "{err}");
    assert!(
        start.elapsed().as_secs() < 60,
        "it must stop within a submission, took {:?}",
        start.elapsed()
    );
    let left: Vec<_> = std::fs::read_dir(&out_dir)
        .map(|d| d.map(|e| e.unwrap().file_name()).collect())
        .unwrap_or_default();
    assert!(left.is_empty(), "files left behind: {left:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `predict --until-converged` and `--budget-ms` stop MC dropout early in whole batches: the
/// summary says how many samples ran, and the planes are those of `--passes` with that
/// count. A budget of 0 runs one batch, a huge tolerance two (the first comparison).
#[test]
fn anytime_predictions_equal_the_passes_they_ran() {
    let dir = temp_dir("anytime");
    let img = format!("{}/rgb/000001.png", dataset());
    let predict = |name: &str, extra: &[&str]| -> Option<(u64, Vec<f32>)> {
        let out_dir = dir.join(name);
        let json = out_dir.join("s.json");
        let mut args = vec![
            "predict",
            &img,
            "--seed",
            "5",
            "--out",
            out_dir.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let out = run_gpu(&args)?;
        assert_success(&out);
        let doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let samples = doc["images"][0]["samples"].as_u64().unwrap();
        let npy = bayesdepth_eval::io::npy::read_f32(out_dir.join("000001_epistemic.npy")).unwrap();
        Some((samples, npy.data))
    };
    let Some((one, one_planes)) = predict("budget", &["--passes", "64", "--budget-ms", "0"]) else {
        return;
    };
    let (two, two_planes) =
        predict("converged", &["--passes", "64", "--until-converged", "1e9"]).unwrap();
    assert!(one > 0 && two == 2 * one && two < 64, "{one} {two}");
    for (samples, planes) in [(one, one_planes), (two, two_planes)] {
        let passes = samples.to_string();
        let (n, want) = predict(&format!("passes{samples}"), &["--passes", &passes]).unwrap();
        assert_eq!(n, samples);
        assert!(
            planes
                .iter()
                .zip(&want)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "{samples} samples"
        );
    }
    let out = bin()
        .args(["predict", &img, "--budget-ms=-3"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--budget-ms"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--weights` picks how the weights are stored on the device: the shipped model's f16
/// weights take half the memory of `--weights f32` where the kernels read textures, and a
/// name it does not take is an error that lists the ones it does.
#[test]
fn the_weights_precision_can_be_chosen() {
    let dir = temp_dir("weights");
    let bench = |weights: &str| -> Option<serde_json::Value> {
        let json = dir.join(format!("{weights}.json"));
        let out = run_gpu(&[
            "bench",
            "--passes",
            "1",
            "--runs",
            "1",
            "--weights",
            weights,
            "--json",
            json.to_str().unwrap(),
        ])?;
        assert_success(&out);
        Some(serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap())
    };
    let Some(half) = bench("as-stored") else {
        return;
    };
    let full = bench("f32").unwrap();
    let (h, f) = (
        half["memory"]["weights"].as_u64().unwrap(),
        full["memory"]["weights"].as_u64().unwrap(),
    );
    // Halved through f16 textures (lavapipe) or f16 pairs in storage buffers (every path's
    // storage reads, on every backend but GL; these tests run on Vulkan). Winograd convs
    // (forced with BAYESDEPTH_WINOGRAD, as scripts/test.sh does for a run, or the device's
    // default, as on Mesa 25) keep their transformed filters in f32, so there only the other
    // convs' weights shrink; the run's Winograd scratch says whether any conv is one.
    let winograd = half["memory"]["winograd"].as_u64().unwrap() > 0;
    if winograd {
        assert!(h < f, "{h} vs {f}");
    } else {
        assert!(10 * h < 6 * f, "{h} vs {f}");
    }
    let out = bin().args(["bench", "--weights", "f8"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("f8") && err.contains("as-stored, f32, f16"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_streamed_ensemble_writes_the_resident_ones_files() {
    let dir = temp_dir("resident");
    let ensemble = format!(
        "{}/../../models/ensemble.safetensors",
        env!("CARGO_MANIFEST_DIR")
    );
    let img = format!(
        "{}/../../examples/images/room_000003.png",
        env!("CARGO_MANIFEST_DIR")
    );
    let predict = |name: &str, extra: &[&str]| {
        let out_dir = dir.join(name);
        let mut args = vec!["predict", &img, "--model", &ensemble, "--passes", "1"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", out_dir.to_str().unwrap()]);
        run_gpu(&args).map(|out| {
            assert_success(&out);
            out_dir
        })
    };
    let Some(resident) = predict("resident", &[]) else {
        return;
    };
    let streamed = predict("streamed", &["--resident", "1"]).unwrap();
    for plane in ["depth", "epistemic", "aleatoric", "total"] {
        let file = format!("room_000003_{plane}.npy");
        let (a, b) = (
            std::fs::read(resident.join(&file)).unwrap(),
            std::fs::read(streamed.join(&file)).unwrap(),
        );
        assert!(a == b, "{file} differs");
    }
    let out = bin()
        .args(["predict", &img, "--model", &ensemble, "--resident", "0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--resident"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

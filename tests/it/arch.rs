//! The one network description (src/arch.rs) against the reference model of weights_tools:
//! the same site list, the same variants, and the loader's tensor list read off it.

use bayesdepth::arch::{site_name, variant_sites, Network, SITE_COUNT, VARIANTS};
use bayesdepth::meta::Widths;

/// weights_tools/model.py's `SITE_NAMES` and `VARIANTS`, printed by its own Python (the
/// environment scripts/test.sh makes; `BAYESDEPTH_PYTHON` names its interpreter).
fn python_description() -> Option<serde_json::Value> {
    let Ok(python) = std::env::var("BAYESDEPTH_PYTHON") else {
        if std::env::var("BAYESDEPTH_REQUIRE_FULL_FIXTURE").as_deref() == Ok("1") {
            panic!("BAYESDEPTH_PYTHON is not set: run through scripts/test.sh");
        }
        eprintln!("!!! ARCH CROSS-CHECK SKIPPED: set BAYESDEPTH_PYTHON to weights_tools' python");
        return None;
    };
    let tools = concat!(env!("CARGO_MANIFEST_DIR"), "/weights_tools");
    let out = std::process::Command::new(python)
        .current_dir(tools)
        .args([
            "-c",
            "import json, model; print(json.dumps({'sites': list(model.SITE_NAMES), 'variants': model.VARIANTS}))",
        ])
        .output()
        .expect("running weights_tools' python");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_slice(&out.stdout).unwrap())
}

#[test]
fn sites_and_variants_equal_weights_tools() {
    let Some(py) = python_description() else {
        return;
    };
    let sites: Vec<String> = (0..SITE_COUNT).map(|i| site_name(i).unwrap()).collect();
    let py_sites: Vec<String> = serde_json::from_value(py["sites"].clone()).unwrap();
    assert_eq!(sites, py_sites);
    assert!(site_name(SITE_COUNT).is_none());
    let py_variants = py["variants"].as_object().unwrap();
    let mut names: Vec<&str> = py_variants.keys().map(String::as_str).collect();
    names.sort_unstable();
    let mut ours = VARIANTS.to_vec();
    ours.sort_unstable();
    assert_eq!(names, ours, "variant names");
    for name in VARIANTS {
        let want: Vec<u32> = serde_json::from_value(py_variants[name].clone()).unwrap();
        assert_eq!(variant_sites(name).unwrap(), want, "variant `{name}`");
    }
}

/// The network read off the description: 20 encoder convs at the paper's widths (a 1x1
/// shortcut in layers 2-4 only, since E0 = E1), 10 decoder convs and the head, with the
/// decoder's concatenated inputs.
#[test]
fn the_description_has_the_papers_layers() {
    let net = Network::new(&Widths::PAPER);
    let convs = net.convs();
    assert_eq!(convs.len(), 1 + 16 + 3 + 10 + 1);
    assert_eq!(
        convs
            .iter()
            .filter(|c| c.name.ends_with("downsample"))
            .count(),
        3
    );
    let iconv3 = convs.iter().find(|c| c.name == "dec.iconv3").unwrap();
    assert_eq!(
        (iconv3.c_in, iconv3.c_skip, iconv3.c_out),
        (128 + 128, 128, 128)
    );
    let iconv0 = convs.iter().find(|c| c.name == "dec.iconv0").unwrap();
    assert_eq!((iconv0.c_in, iconv0.c_skip), (16, 0));
    assert_eq!(net.head.c_out, 2);
}

//! Hostile and malformed weight files: each gets a clear error naming what was wrong, and no
//! panic. The files are built here from the tiny fixture by editing its header or data, so
//! each case says exactly what it breaks. `fuzz/` holds the loader's fuzz target.

use std::path::{Path, PathBuf};

use bayesdepth::{Error, Model};
use safetensors::SafeTensors;
use serde_json::{json, Value};

fn tiny_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tiny.safetensors")
}

/// A tensor as (dtype name, shape, bytes).
type Entry = (String, Vec<usize>, Vec<u8>);

/// The tiny model's tensors and metadata, to be edited.
fn parts() -> (Vec<(String, Entry)>, Value) {
    let bytes = std::fs::read(tiny_path()).unwrap();
    let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
    let meta: Value =
        serde_json::from_str(&meta.metadata().as_ref().unwrap()["bayesdepth"]).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut tensors: Vec<(String, Entry)> = st
        .tensors()
        .into_iter()
        .map(|(n, v)| {
            (
                n,
                (
                    format!("{:?}", v.dtype()),
                    v.shape().to_vec(),
                    v.data().to_vec(),
                ),
            )
        })
        .collect();
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    (tensors, meta)
}

/// Serializes tensors with a `bayesdepth` metadata value (None: no metadata at all).
fn build(tensors: &[(String, Entry)], meta: Option<String>) -> Vec<u8> {
    let mut header = serde_json::Map::new();
    let mut data = Vec::new();
    for (name, (dtype, shape, bytes)) in tensors {
        let start = data.len();
        data.extend_from_slice(bytes);
        header.insert(
            name.clone(),
            json!({"dtype": dtype, "shape": shape, "data_offsets": [start, data.len()]}),
        );
    }
    if let Some(m) = meta {
        header.insert("__metadata__".into(), json!({"bayesdepth": m}));
    }
    raw(
        &serde_json::to_string(&Value::Object(header)).unwrap(),
        &data,
    )
}

fn raw(header: &str, data: &[u8]) -> Vec<u8> {
    let mut out = (header.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

fn load(bytes: &[u8]) -> Result<Model, Error> {
    Model::from_bytes(bytes, Path::new("hostile.safetensors"))
}

/// Asserts the file is refused with a message containing every one of `needles`.
fn refused(what: &str, bytes: &[u8], needles: &[&str]) {
    let err = match load(bytes) {
        Ok(_) => panic!("{what}: accepted"),
        Err(e) => e.to_string(),
    };
    assert!(
        err.contains("hostile.safetensors"),
        "{what}: error does not name the file: {err}"
    );
    for n in needles {
        assert!(err.contains(n), "{what}: `{n}` not in: {err}");
    }
}

fn with_meta(edit: impl FnOnce(&mut Value)) -> Vec<u8> {
    let (t, mut m) = parts();
    edit(&mut m);
    build(&t, Some(m.to_string()))
}

fn with_tensor(name: &str, edit: impl FnOnce(&mut Entry)) -> Vec<u8> {
    let (mut t, m) = parts();
    let e = &mut t.iter_mut().find(|(n, _)| n == name).unwrap().1;
    edit(e);
    build(&t, Some(m.to_string()))
}

#[test]
fn the_unedited_rebuild_loads() {
    let (t, m) = parts();
    let model = load(&build(&t, Some(m.to_string()))).unwrap();
    assert_eq!(model.widths.enc, [8, 8, 16, 32, 40]);
    assert_eq!(model.widths.dec, [6, 8, 12, 24, 40]);
}

#[test]
fn malformed_containers_are_refused() {
    let good = std::fs::read(tiny_path()).unwrap();
    refused("empty file", &[], &["not a valid safetensors file"]);
    refused(
        "truncated in the header length",
        &good[..5],
        &["not a valid safetensors file"],
    );
    refused(
        "truncated in the data",
        &good[..good.len() / 2],
        &["not a valid safetensors file"],
    );
    let mut huge = good.clone();
    huge[..8].copy_from_slice(&(u64::MAX / 2).to_le_bytes());
    refused(
        "header length beyond the file",
        &huge,
        &["not a valid safetensors file"],
    );
    refused(
        "header not JSON",
        &raw("{not json!", &[]),
        &["not a valid safetensors file"],
    );
    refused(
        "header not UTF-8",
        &raw("\u{0}\u{0}", &[0xff, 0xfe]),
        &["not a valid safetensors file"],
    );
}

#[test]
fn bad_offsets_and_dtypes_are_refused() {
    let meta = parts().1.to_string();
    let m = json!({"bayesdepth": meta});
    let overlap = json!({
        "__metadata__": m,
        "a": {"dtype": "F32", "shape": [2], "data_offsets": [0, 8]},
        "b": {"dtype": "F32", "shape": [2], "data_offsets": [4, 12]},
    });
    refused(
        "overlapping offsets",
        &raw(&overlap.to_string(), &[0; 12]),
        &["not a valid safetensors file"],
    );
    let beyond =
        json!({"__metadata__": m, "a": {"dtype": "F32", "shape": [4], "data_offsets": [0, 16]}});
    refused(
        "offsets beyond the data",
        &raw(&beyond.to_string(), &[0; 8]),
        &["not a valid safetensors file"],
    );
    let unknown =
        json!({"__metadata__": m, "a": {"dtype": "F99", "shape": [1], "data_offsets": [0, 4]}});
    refused(
        "unknown dtype",
        &raw(&unknown.to_string(), &[0; 4]),
        &["not a valid safetensors file"],
    );
    let overflow = json!({"__metadata__": m, "a": {"dtype": "F32", "shape": [1u64 << 40, 1u64 << 40, 1u64 << 40], "data_offsets": [0, 4]}});
    refused(
        "shape whose size overflows",
        &raw(&overflow.to_string(), &[0; 4]),
        &["not a valid safetensors file"],
    );
    refused(
        "integer weights",
        &with_tensor("enc.conv1.bias", |e| e.0 = "I32".into()),
        &[
            "`enc.conv1.bias`",
            "expected dtype F32 or F16",
            "got dtype I32",
        ],
    );
}

#[test]
fn bad_metadata_is_refused() {
    let (t, _) = parts();
    refused("no metadata", &build(&t, None), &["no `bayesdepth` key"]);
    refused(
        "metadata not JSON",
        &build(&t, Some("{oops".into())),
        &["metadata `bayesdepth` is not valid"],
    );
    refused(
        "missing field",
        &with_meta(|m| {
            m.as_object_mut()
                .unwrap()
                .remove("heads")
                .map(|_| ())
                .unwrap()
        }),
        &["missing field `heads`"],
    );
    refused(
        "future format",
        &with_meta(|m| m["format"] = json!(2)),
        &["metadata `format`: expected 1, got 2"],
    );
    refused(
        "other arch",
        &with_meta(|m| m["arch"] = json!("vit")),
        &["metadata `arch`"],
    );
    refused(
        "height not a multiple of 32",
        &with_meta(|m| m["input"]["height"] = json!(100)),
        &["`input.height`", "got 100"],
    );
    refused(
        "absurd width",
        &with_meta(|m| m["input"]["width"] = json!(1u64 << 20)),
        &["`input.width`"],
    );
    refused(
        "zero std",
        &with_meta(|m| m["input"]["std"] = json!([0.2, 0.0, 0.2])),
        &["`input.std`"],
    );
    refused(
        "site out of range",
        &with_meta(|m| m["dropout"]["sites"] = json!([3, 27])),
        &["`dropout.sites`", "got 27"],
    );
    refused(
        "site twice",
        &with_meta(|m| m["dropout"]["sites"] = json!([3, 3])),
        &["site 3 is listed twice"],
    );
    refused(
        "p = 1",
        &with_meta(|m| m["dropout"]["p"] = json!(1.0)),
        &["`dropout.p`", "got 1"],
    );
    refused(
        "unknown mode",
        &with_meta(|m| m["dropout"]["mode"] = json!("block")),
        &["`dropout.mode`", "`block`"],
    );
    refused(
        "unknown depth head",
        &with_meta(|m| m["heads"]["depth"] = json!("relu")),
        &["`heads.depth`"],
    );
    refused(
        "inverted sigmoid range",
        &with_meta(|m| m["heads"]["depth"] = json!("sigmoid_range(5,1)")),
        &["`heads.depth`"],
    );
    refused(
        "negative max depth",
        &with_meta(|m| m["max_depth"] = json!(-1.0)),
        &["`max_depth`"],
    );
    refused(
        "zero members",
        &with_meta(|m| m["members"] = json!(0)),
        &["`members`"],
    );
    refused(
        "members without prefixes",
        &with_meta(|m| m["members"] = json!(2)),
        &["`member.0.enc.conv1.weight`"],
    );
}

#[test]
fn tensors_that_do_not_fit_the_architecture_are_refused() {
    refused(
        "wrong input channels of the stem",
        &with_tensor("enc.conv1.weight", |e| {
            e.1 = vec![8, 2, 7, 7];
            e.2.truncate(8 * 2 * 49 * 4);
        }),
        &[
            "`enc.conv1.weight`",
            "expected shape [8, 3, 7, 7]",
            "got shape [8, 2, 7, 7]",
        ],
    );
    refused(
        "widths that do not fit together (iconv without its skip channels)",
        &with_tensor("dec.iconv2.weight", |e| {
            e.1 = vec![12, 12, 3, 3];
            e.2.truncate(12 * 12 * 9 * 4);
        }),
        &[
            "`dec.iconv2.weight`",
            "expected shape [12, 20, 3, 3]",
            "got shape [12, 12, 3, 3]",
        ],
    );
    refused(
        "a bias of the wrong length",
        &with_tensor("dec.head0.bias", |e| {
            e.1 = vec![3];
            e.2.extend_from_slice(&[0; 4]);
        }),
        &["`dec.head0.bias`", "expected shape [2]"],
    );
    refused(
        "a NaN weight",
        &with_tensor("enc.layer3.1.conv2.weight", |e| {
            e.2[40..44].copy_from_slice(&f32::NAN.to_le_bytes())
        }),
        &[
            "`enc.layer3.1.conv2.weight`",
            "expected finite values",
            "NaN at flat index 10",
        ],
    );
    refused(
        "an infinite f16 weight",
        &with_tensor("dec.upconv0.bias", |e| {
            e.0 = "F16".into();
            e.2 = [0x00u8, 0x7c].repeat(6); // +inf in f16
        }),
        &["`dec.upconv0.bias`", "inf at flat index 0"],
    );
    let (mut t, m) = parts();
    t.retain(|(n, _)| n != "enc.layer2.0.downsample.weight");
    refused(
        "a missing tensor",
        &build(&t, Some(m.to_string())),
        &["`enc.layer2.0.downsample.weight`", "got none"],
    );
    let (mut t, m) = parts();
    t.push((
        "dec.head1.weight".into(),
        ("F32".into(), vec![1], vec![0; 4]),
    ));
    refused(
        "an unexpected tensor",
        &build(&t, Some(m.to_string())),
        &["`dec.head1.weight`", "no such tensor"],
    );
    refused(
        "an absurd width",
        &with_tensor("enc.conv1.weight", |e| {
            e.1 = vec![100_000, 3, 7, 1];
            e.2 = vec![0; 100_000 * 3 * 7 * 4];
        }),
        &["`enc.conv1.weight`", "1 <= C <= 8192"],
    );
}

#[test]
fn f16_files_load_to_the_same_values_within_rounding() {
    let (mut t, m) = parts();
    let original: Vec<(String, Entry)> = t.clone();
    for (_, e) in t.iter_mut() {
        let vals: Vec<f32> =
            e.2.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
        e.0 = "F16".into();
        e.2 = vals
            .iter()
            .flat_map(|v| half::f16::from_f32(*v).to_le_bytes())
            .collect();
    }
    let m16 = load(&build(&t, Some(m.to_string()))).unwrap();
    let m32 = load(&build(&original, Some(m.to_string()))).unwrap();
    assert_eq!(m16.stored_dtype, bayesdepth::meta::StoredDtype::F16);
    for (name, a) in &m32.members()[0].convs {
        let b = &m16.members()[0].convs[name];
        for (x, y) in a.weight.iter().zip(&b.weight) {
            assert!(
                (x - y).abs() <= x.abs() * 2f32.powi(-11) + 2f32.powi(-24),
                "{name}: {x} vs {y}"
            );
        }
    }
}

#[test]
fn a_missing_file_is_an_io_error_naming_it() {
    let err = Model::load("/nonexistent/model.safetensors").unwrap_err();
    assert!(matches!(err, Error::Io { .. }));
    assert!(
        err.to_string().contains("/nonexistent/model.safetensors"),
        "{err}"
    );
}

#[test]
fn the_first_members_of_an_ensemble_can_be_kept() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/ensemble.safetensors");
    let all = Model::load(&path).unwrap();
    assert_eq!(all.member_count(), 3);
    let mut two = all.clone();
    two.keep_members(2).unwrap();
    assert_eq!(two.member_count(), 2);
    for (kept, original) in two.members().iter().zip(all.members()) {
        for (name, conv) in &kept.convs {
            assert_eq!(conv.weight, original.convs[name].weight, "{name}");
            assert_eq!(conv.bias, original.convs[name].bias, "{name}");
        }
    }
    // The members differ, so the zip above compared the first two, not any two.
    let (first, second) = (&all.members()[0].convs, &all.members()[1].convs);
    assert_ne!(first["dec.head0"].weight, second["dec.head0"].weight);
    for n in [0, 4] {
        let err = all.clone().keep_members(n).unwrap_err();
        assert!(matches!(err, Error::InvalidInput { .. }), "{n}: {err}");
        assert!(err.to_string().contains("3 member(s)"), "{n}: {err}");
    }
}

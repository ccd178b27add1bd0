//! naga parses and validates every shader as it is composed at run time (no GPU needed).

use bayesdepth::diagnostics::ConvGeometry;
use bayesdepth::kernels::conv2d::{Activation, Conv2dSpec, Dropout, DropoutMode, Padding};
use bayesdepth::kernels::philox::{self, dropout_mask_source, MaskDispatch};
use bayesdepth::kernels::{dropout, finalize, head, maxpool, preprocess, welford_update};
use bayesdepth::{ConvPath, ConvReads};

fn validate(name: &str, source: &str) {
    validate_with(name, source, naga::valid::Capabilities::empty());
}

/// Validates with only `caps` beyond the baseline: a shader that uses more is an error.
fn validate_with(name: &str, source: &str, caps: naga::valid::Capabilities) {
    let module = naga::front::wgsl::parse_str(source)
        .unwrap_or_else(|e| panic!("{name}: parse error:\n{}", e.emit_to_string(source)));
    naga::valid::Validator::new(naga::valid::ValidationFlags::all(), caps)
        .validate(&module)
        .unwrap_or_else(|e| panic!("{name}: validation error:\n{}", e.emit_to_string(source)));
}

#[test]
fn every_fixed_shader_validates() {
    validate("maxpool", &maxpool::source(false, false).unwrap());
    validate("maxpool quads", &maxpool::source(true, false).unwrap());
    validate(
        "maxpool quads, textures",
        &maxpool::source(true, true).unwrap(),
    );
    validate("dropout", &dropout::source(false, false, false).unwrap());
    validate(
        "dropout, 4 per invocation",
        &dropout::source(true, false, false).unwrap(),
    );
    validate(
        "dropout, 4 per invocation, textures",
        &dropout::source(true, true, false).unwrap(),
    );
    validate(
        "dropout, 4 per invocation, channel mode",
        &dropout::source(true, false, true).unwrap(),
    );
    validate("preprocess", &preprocess::source().unwrap());
    validate("head", &head::source(13, 8, false, false).unwrap());
    // Rows of whole vec4 pairs, an invocation's 8, 16 and 32 pixels.
    for p in [8, 16, 32] {
        validate(
            &format!("head quads, {p} pixels"),
            &head::source(256, p, false, false).unwrap(),
        );
        validate(
            &format!("head textures, {p} pixels"),
            &head::source(256, p, true, false).unwrap(),
        );
    }
    // unpack2x16float: naga asks for SHADER_FLOAT16_IN_FLOAT32 (every backend but GL has it).
    let f16_pairs = naga::valid::Capabilities::SHADER_FLOAT16_IN_FLOAT32;
    validate_with(
        "head quads, f16 weights",
        &head::source(8, 8, false, true).unwrap(),
        f16_pairs,
    );
    validate_with(
        "head, f16 weights",
        &head::source(13, 8, false, true).unwrap(),
        f16_pairs,
    );
    validate("finalize", &finalize::source(false).unwrap());
    validate("finalize, same size", &finalize::source(true).unwrap());
    validate(
        "preprocess, same size",
        &preprocess::variant_source(false, true).unwrap(),
    );
    validate("welford_update", &welford_update::source().unwrap());
    validate("philox_fill", &philox::fill_source().unwrap());
    for (workgroup, per_invocation) in [(64, 1), (8, 7), (256, 3)] {
        let shape = MaskDispatch {
            workgroup,
            per_invocation,
        };
        validate("dropout_mask", &dropout_mask_source(shape).unwrap());
    }
}

/// The conv2d specializations: every combination of what changes the template's structure
/// (the conv path, the skip input with its upsample, dropout, 1, 2 or 4 channels per lane or
/// 16- and 64-channel tiles, vec4 or scalar stores), each with two of twelve geometries that
/// between them give every kernel size, stride, padding, tile width (4 to 32) and row count
/// (1, 2, 4). Each in the path it names: the per-lane and tiled ones must need no capability
/// at all, the subgroup one only subgroups. (The full product of all of these took 5 minutes in a debug build.) Half
/// the picks add a residual, which without dropout keeps the direct paths' epilogue loop
/// (STORE_ACT 0), and the picks take each activation in turn: without dropout or residual
/// the direct paths' stores apply it, a constant of the source (STORED_ACT). Elsewhere the
/// activation and the dropout mode are runtime parameters, and so is the residual where the
/// layer drops out or runs tiled: the last checks show they leave the source unchanged.
#[test]
fn every_conv2d_specialization_validates() {
    // (k, stride, pad, padding, h_in, w_in); the output widths 6, 8, 36, 13, 32, 16, 13, 32,
    // 10, 8, 32, 16 need vec4 stores where they are multiples of 4.
    let geometries = [
        (1, 1, 0, Padding::Zero, 16, 6),
        (1, 2, 0, Padding::Zero, 16, 16),
        (3, 1, 1, Padding::Zero, 16, 36),
        (3, 1, 1, Padding::Reflect, 5, 13),
        (3, 2, 1, Padding::Zero, 9, 64),
        (3, 1, 1, Padding::Reflect, 2, 16),
        (3, 2, 1, Padding::Reflect, 16, 26),
        (7, 2, 3, Padding::Zero, 16, 64),
        (7, 2, 3, Padding::Zero, 8, 20),
        (3, 1, 1, Padding::Zero, 1, 8),
        (1, 1, 0, Padding::Reflect, 4, 32),
        (3, 1, 1, Padding::Zero, 12, 16),
    ];
    let mut count = 0;
    for loads in [ConvPath::PerLane, ConvPath::Subgroup, ConvPath::Tiled] {
        for (upsample, c_b) in [(false, 0), (true, 2)] {
            for dropout in [None, Some(DropoutMode::Element)] {
                for c_out in [5, 16, 40] {
                    for pick in [count, count * 7 + 3] {
                        let (k, stride, pad, padding, h, w) = geometries[pick % geometries.len()];
                        // An upsampled input has an even size.
                        let (h, w) = if upsample {
                            (h + h % 2, w + w % 2)
                        } else {
                            (h, w)
                        };
                        let spec = Conv2dSpec {
                            padding,
                            upsample,
                            c_b,
                            act: [Activation::None, Activation::Relu, Activation::Elu][pick % 3],
                            residual: pick % 2 == 1,
                            dropout: dropout.map(|mode| Dropout {
                                site: 3,
                                p: 0.3,
                                mode,
                            }),
                            ..Conv2dSpec::plain(k, stride, pad, 3, c_out, h, w)
                        };
                        // The direct paths both through buffers and through textures.
                        for reads in [ConvReads::Storage, ConvReads::Texture] {
                            let geometry = ConvGeometry::from(loads).with_reads(reads);
                            let name = format!("conv2d {geometry:?} {spec:?}");
                            let source = spec.source(geometry).unwrap();
                            if reads == ConvReads::Storage || loads == ConvPath::Tiled {
                                // f16 pairs of storage weights (unpack2x16float), with W of
                                // 1, 2 and 4 lane channels on the direct paths.
                                let half = spec.source_with(geometry, true).unwrap();
                                assert_ne!(half, source);
                                let caps = naga::valid::Capabilities::SHADER_FLOAT16_IN_FLOAT32
                                    | if loads == ConvPath::Subgroup {
                                        naga::valid::Capabilities::SUBGROUP
                                    } else {
                                        naga::valid::Capabilities::empty()
                                    };
                                validate_with(&format!("{name}, f16 weights"), &half, caps);
                            } else {
                                // Weight textures take no f16 pairs.
                                assert!(spec.source_with(geometry, true).is_err(), "{name}");
                            }
                            match loads {
                                ConvPath::PerLane | ConvPath::Tiled => validate(&name, &source),
                                ConvPath::Subgroup => validate_with(
                                    &name,
                                    &source,
                                    naga::valid::Capabilities::SUBGROUP,
                                ),
                            }
                        }
                    }
                    count += 1;
                }
            }
        }
    }
    assert_eq!(count, 3 * 2 * 2 * 3);
    for loads in [ConvPath::PerLane, ConvPath::Subgroup, ConvPath::Tiled] {
        let plain = Conv2dSpec::plain(3, 1, 1, 3, 16, 16, 16);
        let elu = Conv2dSpec {
            act: Activation::Elu,
            ..plain
        };
        // The direct paths' stores apply an activation that is the whole epilogue.
        assert_eq!(
            plain.source(loads).unwrap() == elu.source(loads).unwrap(),
            loads == ConvPath::Tiled
        );
        let fused = Conv2dSpec {
            residual: true,
            ..elu
        };
        // Without dropout a residual keeps the epilogue loop of the direct paths, with the
        // activation a runtime parameter again.
        assert_eq!(
            plain.source(loads).unwrap() == fused.source(loads).unwrap(),
            loads == ConvPath::Tiled
        );
        assert_eq!(
            fused.source(loads).unwrap(),
            Conv2dSpec {
                act: Activation::Relu,
                ..fused
            }
            .source(loads)
            .unwrap()
        );
        let dropout = |mode, site, p, residual| Conv2dSpec {
            dropout: Some(Dropout { site, p, mode }),
            residual,
            ..elu
        };
        assert_eq!(
            dropout(DropoutMode::Element, 3, 0.3, true)
                .source(loads)
                .unwrap(),
            dropout(DropoutMode::Channel, 17, 0.5, false)
                .source(loads)
                .unwrap()
        );
        assert_ne!(
            plain.source(loads).unwrap(),
            dropout(DropoutMode::Element, 3, 0.3, false)
                .source(loads)
                .unwrap()
        );
    }
}

/// Every uniform struct the kernels bind has the same layout in WGSL (naga's layouter, as the
/// driver sees it) as the Rust struct that fills it: the same named fields at the same byte
/// offsets, and the same size. A field added on one side only, reordered or padded
/// differently fails here instead of as wrong numbers on the GPU.
#[test]
fn uniform_layouts_match_their_rust_structs() {
    let source = |stem: &str| -> String {
        match stem {
            "conv2d" => {
                let spec = Conv2dSpec {
                    dropout: Some(Dropout {
                        site: 3,
                        p: 0.3,
                        mode: DropoutMode::Element,
                    }),
                    ..Conv2dSpec::plain(3, 1, 1, 3, 16, 16, 16)
                };
                spec.source(ConvPath::PerLane).unwrap()
            }
            "finalize" => finalize::source(false).unwrap(),
            "head" => head::source(256, 32, false, false).unwrap(),
            "maxpool" => maxpool::source(true, false).unwrap(),
            "dropout" => dropout::source(true, false, false).unwrap(),
            "preprocess" => preprocess::source().unwrap(),
            "welford_update" => welford_update::source().unwrap(),
            "philox_fill" => philox::fill_source().unwrap(),
            "dropout_mask" => dropout_mask_source(MaskDispatch {
                workgroup: 64,
                per_invocation: 1,
            })
            .unwrap(),
            other => panic!("no source for `{other}`"),
        }
    };
    let layouts = bayesdepth::kernels::uniform_layouts();
    assert!(layouts.len() >= 8, "expected every kernel's uniforms");
    for (stem, struct_name, host) in layouts {
        let src = source(stem);
        let module = naga::front::wgsl::parse_str(&src)
            .unwrap_or_else(|e| panic!("{stem}: {}", e.emit_to_string(&src)));
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).unwrap();
        let (handle, ty) = module
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some(struct_name))
            .unwrap_or_else(|| panic!("{stem}: no WGSL struct `{struct_name}`"));
        let naga::TypeInner::Struct { members, .. } = &ty.inner else {
            panic!("{stem}: `{struct_name}` is not a struct");
        };
        let wgsl_fields: Vec<(String, usize)> = members
            .iter()
            .filter_map(|m| {
                let name = m.name.clone().unwrap_or_default();
                (!name.starts_with('_')).then_some((name, m.offset as usize))
            })
            .collect();
        let host_fields: Vec<(String, usize)> = host
            .fields
            .iter()
            .map(|(n, o)| (n.to_string(), *o))
            .collect();
        assert_eq!(
            wgsl_fields, host_fields,
            "{stem}: `{struct_name}` fields (name, offset) differ between WGSL and Rust"
        );
        assert_eq!(
            layouter[handle].size as usize, host.size,
            "{stem}: `{struct_name}` size differs between WGSL and Rust"
        );
    }
}

/// The conv kernel on every workgroup geometry a device can get (per-lane loads on 8 lanes,
/// subgroup loads on one subgroup of 8, 16, 32 or 64 lanes, tiles on at most 64, 128 or 256)
/// validates, for the stem, a
/// strided 3x3 with a residual, an upsampling conv with a skip and dropout, and a narrow
/// layer whose row is shorter than the subgroup.
#[test]
fn conv2d_validates_on_every_subgroup_width() {
    let specs = [
        Conv2dSpec::plain(7, 2, 3, 3, 64, 32, 48),
        Conv2dSpec {
            residual: true,
            ..Conv2dSpec::plain(3, 2, 1, 16, 40, 12, 20)
        },
        Conv2dSpec {
            padding: Padding::Reflect,
            upsample: true,
            c_b: 5,
            dropout: Some(Dropout {
                site: 20,
                p: 0.2,
                mode: DropoutMode::Channel,
            }),
            ..Conv2dSpec::plain(3, 1, 1, 6, 16, 16, 24)
        },
        Conv2dSpec::plain(1, 1, 0, 8, 8, 4, 4),
    ];
    let geometries = [
        bayesdepth::diagnostics::ConvGeometry::PER_LANE,
        bayesdepth::diagnostics::ConvGeometry::subgroup(8),
        bayesdepth::diagnostics::ConvGeometry::subgroup(16),
        bayesdepth::diagnostics::ConvGeometry::subgroup(32),
        bayesdepth::diagnostics::ConvGeometry::subgroup(64),
        bayesdepth::diagnostics::ConvGeometry::tiled(64),
        bayesdepth::diagnostics::ConvGeometry::tiled(128),
        bayesdepth::diagnostics::ConvGeometry::tiled(256),
    ];
    // The tiled path with every register tile too.
    let tiles = bayesdepth::RegisterTile::NAMES.map(|(_, tile)| {
        bayesdepth::diagnostics::ConvGeometry::tiled(256).with_register_tile(tile)
    });
    for geometry in geometries.into_iter().chain(tiles) {
        for spec in specs {
            spec.validate().unwrap();
            let source = spec.source(geometry).unwrap();
            let name = format!("conv2d {geometry:?} {spec:?}");
            match geometry.path {
                ConvPath::PerLane | ConvPath::Tiled => validate(&name, &source),
                ConvPath::Subgroup => {
                    validate_with(&name, &source, naga::valid::Capabilities::SUBGROUP)
                }
            }
        }
    }
}

//! naga parses and validates every shader as it is composed at run time (no GPU needed).

use bayesdepth::kernels::conv2d::{Activation, Conv2dSpec, Dropout, DropoutMode, Padding};
use bayesdepth::kernels::philox::{dropout_mask_source, MaskDispatch};
use bayesdepth::kernels::{finalize, head, preprocess, template, welford_update};

fn validate(name: &str, source: &str) {
    let module = naga::front::wgsl::parse_str(source)
        .unwrap_or_else(|e| panic!("{name}: parse error:\n{}", e.emit_to_string(source)));
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    )
    .validate(&module)
    .unwrap_or_else(|e| panic!("{name}: validation error:\n{}", e.emit_to_string(source)));
}

#[test]
fn every_fixed_shader_validates() {
    validate("maxpool", include_str!("../../shaders/maxpool.wgsl"));
    validate("preprocess", &preprocess::source().unwrap());
    validate("head", &head::source().unwrap());
    validate("finalize", &finalize::source().unwrap());
    validate("welford_update", &welford_update::source().unwrap());
    let philox_fill = template::fill(
        "philox_fill.wgsl",
        include_str!("../../shaders/philox_fill.wgsl"),
        &[("philox", template::PHILOX_WGSL.to_string())],
    )
    .unwrap();
    validate("philox_fill", &philox_fill);
    for (workgroup, per_invocation) in [(64, 1), (8, 7), (256, 3)] {
        let shape = MaskDispatch {
            workgroup,
            per_invocation,
        };
        validate("dropout_mask", &dropout_mask_source(shape).unwrap());
    }
}

/// Every conv2d specialization the kernel can compose: each kernel size with its padding,
/// both strides, every tile width, both paddings, with and without the upsample, the skip
/// input and dropout, and every channels-per-lane width (5, 16 and 40 output channels give 1,
/// 2 and 4). Residual, activation and the dropout mode are runtime parameters: the last checks
/// show they leave the source unchanged.
#[test]
fn every_conv2d_specialization_validates() {
    let mut count = 0;
    for (k, pad) in [(1, 0), (3, 1), (7, 3)] {
        for stride in [1, 2] {
            for w_in in [8, 16, 32] {
                for padding in [Padding::Zero, Padding::Reflect] {
                    for (upsample, c_b) in [(false, 0), (true, 2)] {
                        for dropout in [None, Some(DropoutMode::Element)] {
                            for c_out in [5, 16, 40] {
                                let spec = Conv2dSpec {
                                    padding,
                                    upsample,
                                    c_b,
                                    dropout: dropout.map(|mode| Dropout {
                                        site: 3,
                                        p: 0.3,
                                        mode,
                                    }),
                                    ..Conv2dSpec::plain(k, stride, pad, 3, c_out, 16, w_in)
                                };
                                validate(&format!("conv2d {spec:?}"), &spec.source().unwrap());
                                count += 1;
                            }
                        }
                    }
                }
            }
        }
    }
    assert_eq!(count, 3 * 2 * 3 * 2 * 2 * 2 * 3);
    let plain = Conv2dSpec::plain(3, 1, 1, 3, 16, 16, 16);
    let fused = Conv2dSpec {
        act: Activation::Elu,
        residual: true,
        ..plain
    };
    assert_eq!(plain.source().unwrap(), fused.source().unwrap());
    let dropout = |mode, site, p| Conv2dSpec {
        dropout: Some(Dropout { site, p, mode }),
        ..fused
    };
    assert_eq!(
        dropout(DropoutMode::Element, 3, 0.3).source().unwrap(),
        dropout(DropoutMode::Channel, 17, 0.5).source().unwrap()
    );
    assert_ne!(
        plain.source().unwrap(),
        dropout(DropoutMode::Element, 3, 0.3).source().unwrap()
    );
}

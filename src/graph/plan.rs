//! The ops of docs/specification.md section 2 for one input size, tensor lifetimes, and the assignment of
//! tensors to reusable activation buffers ("slots").

use crate::kernels::conv2d::{Conv2dSpec, Dropout};
use crate::kernels::maxpool;
use crate::arch::{Conv, Network};
use crate::model::{DropoutSettings, Widths};
use crate::{Error, Result};

/// Index of a tensor in [`Plan::tensors`]. Tensor 0 is the network input.
pub type TensorId = usize;

/// A tensor: its name and size in f32 elements (of all its samples).
#[derive(Clone, Debug)]
pub struct Tensor {
    pub name: String,
    pub len: usize,
    /// Whether it holds one tensor per MC sample of a batch ([`Plan::batch`] of them): what
    /// the repeated suffix writes. The prefix's tensors are computed once and read by every
    /// sample.
    pub per_sample: bool,
}

/// What an op computes.
#[derive(Clone, Debug)]
pub enum OpKind {
    /// A conv with weights `weights` (a name in [`crate::model::NetWeights`]).
    Conv {
        weights: String,
        spec: Conv2dSpec,
        a: TensorId,
        b: Option<TensorId>,
        residual: Option<TensorId>,
    },
    MaxPool {
        src: TensorId,
        c: u32,
        h: u32,
        w: u32,
    },
    /// The masks of one dropout site drawn over `src` (c planes of `plane` elements), a
    /// tensor of the deterministic prefix, once per sample: the first site split off its conv
    /// ([`Plan::batched`]).
    Dropout {
        src: TensorId,
        dropout: Dropout,
        c: u32,
        plane: u32,
    },
    /// The full-resolution head: reads `src`, writes the accumulators.
    Head { src: TensorId, c_in: u32 },
}

/// One kernel launch.
#[derive(Clone, Debug)]
pub struct Op {
    pub kind: OpKind,
    /// The tensor it writes (none for the head).
    pub out: Option<TensorId>,
}

impl Op {
    fn inputs(&self) -> Vec<TensorId> {
        match &self.kind {
            OpKind::Conv { a, b, residual, .. } => {
                [Some(*a), *b, *residual].into_iter().flatten().collect()
            }
            OpKind::MaxPool { src, .. }
            | OpKind::Dropout { src, .. }
            | OpKind::Head { src, .. } => vec![*src],
        }
    }

    pub fn is_stochastic(&self) -> bool {
        match &self.kind {
            OpKind::Conv { spec, .. } => spec.dropout.is_some(),
            OpKind::Dropout { .. } => true,
            OpKind::MaxPool { .. } | OpKind::Head { .. } => false,
        }
    }

    #[cfg_attr(not(feature = "diagnostics"), allow(dead_code))]
    pub fn flops(&self) -> u64 {
        match &self.kind {
            OpKind::Conv { spec, .. } => spec.flops(),
            OpKind::MaxPool { c, h, w, .. } => {
                9 * crate::kernels::elements(&[*c, maxpool::out_size(*h), maxpool::out_size(*w)]) as u64
            }
            OpKind::Dropout { .. } | OpKind::Head { .. } => 0,
        }
    }
}

/// The ops of one pass at one input size, and where each tensor lives.
#[derive(Clone, Debug)]
pub struct Plan {
    pub height: u32,
    pub width: u32,
    pub tensors: Vec<Tensor>,
    pub ops: Vec<Op>,
    /// Index of the first op that applies dropout (`ops.len()` when none does).
    #[cfg(any(test, feature = "internals"))]
    pub first_stochastic: usize,
    /// Ops before this index are the deterministic prefix, computed once per image and reused
    /// by every pass; the rest (at least the head) is repeated. 0 for ensembles, whose members
    /// each run in full.
    pub repeat_from: usize,
    /// MC samples per dispatch of the repeated ops (1: one pass at a time).
    pub batch: u32,
    /// The slot each tensor lives in.
    pub slot_of: Vec<usize>,
    /// Size of each slot in f32 elements (the largest tensor it holds).
    pub slot_len: Vec<usize>,
}

impl Plan {
    /// The samples one dispatch of op `i` computes: the batch for the repeated ops, one for
    /// the prefix.
    pub fn samples_of(&self, i: usize) -> u32 {
        if i >= self.repeat_from {
            self.batch
        } else {
            1
        }
    }

    /// Plans the resnet18-unet with widths `w` at `height` x `width`, dropout as `dropout`;
    /// `ensemble` repeats the whole network (one run per member) instead of the suffix.
    #[cfg(any(test, feature = "internals"))]
    pub fn new(
        w: &Widths,
        height: u32,
        width: u32,
        dropout: &DropoutSettings,
        ensemble: bool,
    ) -> Result<Self> {
        Self::batched(w, height, width, dropout, ensemble, 1)
    }

    /// [`Plan::new`] with `batch` MC samples per dispatch of the repeated ops: every tensor
    /// they write holds `batch` samples.
    pub fn batched(
        w: &Widths,
        height: u32,
        width: u32,
        dropout: &DropoutSettings,
        ensemble: bool,
        batch: u32,
    ) -> Result<Self> {
        if batch == 0 {
            return Err(Error::invalid(
                "batch",
                "expected at least 1 MC sample per dispatch, got 0",
            ));
        }
        if height < 64 || width < 64 || !height.is_multiple_of(32) || !width.is_multiple_of(32) {
            return Err(Error::invalid(
                "input size",
                format!("expected multiples of 32, at least 64, got {height}x{width}"),
            ));
        }
        let mut b = Builder {
            tensors: vec![],
            ops: vec![],
            dropout,
        };
        let input = b.tensor("input", 3, height, width);
        let net = Network::new(w);

        // Encoder.
        let f0 = b.conv(&net.stem, height, width, input, None, None);
        let (h2, w2) = (height / 2, width / 2);
        let mut x = b.tensor("enc.maxpool", net.stem.c_out, h2 / 2, w2 / 2);
        b.ops.push(Op {
            kind: OpKind::MaxPool {
                src: f0,
                c: net.stem.c_out,
                h: h2,
                w: w2,
            },
            out: Some(x),
        });
        let mut feats = vec![f0];
        let (mut hc, mut wc) = (h2 / 2, w2 / 2);
        for blocks in &net.layers {
            for blk in blocks {
                let y = b.conv(&blk.conv1, hc, wc, x, None, None);
                let short = match &blk.downsample {
                    Some(ds) => b.conv(ds, hc, wc, x, None, None),
                    None => x,
                };
                hc /= blk.conv1.stride;
                wc /= blk.conv1.stride;
                x = b.conv(&blk.conv2, hc, wc, y, None, Some(short));
            }
            feats.push(x);
        }

        // Decoder.
        let (mut hc, mut wc) = (height / 32, width / 32);
        for stage in &net.decoder {
            let u = b.conv(&stage.upconv, hc, wc, x, None, None);
            hc *= 2;
            wc *= 2;
            let skip = (stage.i > 0).then(|| feats[stage.i - 1]);
            x = b.conv(&stage.iconv, hc, wc, u, skip, None);
        }
        b.ops.push(Op {
            kind: OpKind::Head {
                src: x,
                c_in: net.head.c_in,
            },
            out: None,
        });

        let mut first_stochastic = b
            .ops
            .iter()
            .position(Op::is_stochastic)
            .unwrap_or(b.ops.len());
        if !ensemble && first_stochastic < b.ops.len() - 1 && b.split_dropout(first_stochastic) {
            first_stochastic += 1;
        }
        let head = b.ops.len() - 1;
        let repeat_from = if ensemble {
            0
        } else {
            first_stochastic.min(head)
        };
        let mut tensors = b.tensors;
        for op in &b.ops[repeat_from..] {
            if let Some(t) = op.out {
                tensors[t].per_sample = true;
                tensors[t].len *= batch as usize;
            }
        }
        let (slot_of, slot_len) = assign_slots(&tensors, &b.ops, repeat_from);
        Ok(Self {
            height,
            width,
            tensors,
            ops: b.ops,
            #[cfg(any(test, feature = "internals"))]
            first_stochastic,
            repeat_from,
            batch,
            slot_of,
            slot_len,
        })
    }

    /// Sum of all activation tensors, in bytes: what a plan without reuse would allocate.
    #[cfg(any(test, feature = "internals"))]
    pub fn tensor_bytes(&self) -> u64 {
        self.tensors.iter().map(|t| t.len as u64 * 4).sum()
    }

    /// Bytes of the activation slots after reuse.
    pub fn slot_bytes(&self) -> u64 {
        self.slot_len.iter().map(|&l| l as u64 * 4).sum()
    }

    /// FLOPs of one pass (multiply-adds counted twice), and of the prefix alone.
    #[cfg_attr(not(feature = "diagnostics"), allow(dead_code))]
    pub fn flops(&self) -> (u64, u64) {
        let total = self.ops.iter().map(Op::flops).sum();
        let prefix = self.ops[..self.repeat_from].iter().map(Op::flops).sum();
        (total, prefix)
    }
}

struct Builder<'a> {
    tensors: Vec<Tensor>,
    ops: Vec<Op>,
    dropout: &'a DropoutSettings,
}

impl Builder<'_> {
    fn tensor(&mut self, name: &str, c: u32, h: u32, w: u32) -> TensorId {
        self.tensors.push(Tensor {
            name: name.to_string(),
            len: c as usize * h as usize * w as usize,
            per_sample: false,
        });
        self.tensors.len() - 1
    }

    /// Adds `layer` reading `a` (and the skip `b`, the shortcut `residual`) at an input of
    /// `h` x `w`, with dropout where the settings drop its site.
    fn conv(
        &mut self,
        layer: &Conv,
        h: u32,
        w: u32,
        a: TensorId,
        b: Option<TensorId>,
        residual: Option<TensorId>,
    ) -> TensorId {
        let name = layer.name.as_str();
        let dropout = layer
            .site
            .filter(|&site| self.dropout.drops(site))
            .map(|site| Dropout {
                site,
                p: self.dropout.p,
                mode: self.dropout.mode,
            });
        let spec = Conv2dSpec {
            dropout,
            ..layer.spec(h, w)
        };
        let (h, w) = spec.out_size();
        let out = self.tensor(name, spec.c_out, h, w);
        self.ops.push(Op {
            kind: OpKind::Conv {
                weights: name.to_string(),
                spec,
                a,
                b,
                residual,
            },
            out: Some(out),
        });
        out
    }

    /// Splits the dropout off conv `i`, which reads only the deterministic prefix (nothing
    /// before the first stochastic op drops out): the conv writes its output without dropout
    /// into a new tensor of the prefix, computed once per image, and a [`OpKind::Dropout`]
    /// after it draws each sample's masks into the conv's old output. Every reader sees the
    /// same values as before, bit for bit (the same decision and product as the epilogue).
    /// False (nothing changed) where op `i` is not a conv with dropout.
    fn split_dropout(&mut self, i: usize) -> bool {
        let op = &mut self.ops[i];
        let (OpKind::Conv { spec, .. }, Some(out)) = (&mut op.kind, op.out) else {
            return false;
        };
        let Some(dropout) = spec.dropout.take() else {
            return false;
        };
        let (h, w) = spec.out_size();
        let c = spec.c_out;
        let before = self.tensor(&format!("{} before dropout", self.tensors[out].name), c, h, w);
        self.ops[i].out = Some(before);
        self.ops.insert(
            i + 1,
            Op {
                kind: OpKind::Dropout {
                    src: before,
                    dropout,
                    c,
                    plane: h * w,
                },
                out: Some(out),
            },
        );
        true
    }
}

/// Slot assignment over lifetimes. A tensor lives from the op that writes it (the input: from
/// op 0) to its last reader, both inclusive, so an op's output never shares a buffer with its
/// inputs; one written by the prefix and read by the repeated suffix lives to the end, since
/// every pass reads it again. Tensors are placed largest first, each into the first slot none
/// of whose tensors' lifetimes overlap its own (a new slot if none), so a slot is as large as
/// its first tensor: greedy-by-size, near optimal for these chains.
fn assign_slots(tensors: &[Tensor], ops: &[Op], repeat_from: usize) -> (Vec<usize>, Vec<usize>) {
    let n = tensors.len();
    let mut def = vec![0usize; n];
    let mut last = vec![0usize; n];
    for (i, op) in ops.iter().enumerate() {
        if let Some(o) = op.out {
            def[o] = i;
            last[o] = last[o].max(i);
        }
        for t in op.inputs() {
            last[t] = last[t].max(i);
        }
    }
    for t in 0..n {
        let defined_in_prefix = t == 0 || def[t] < repeat_from;
        if defined_in_prefix && last[t] >= repeat_from {
            last[t] = usize::MAX;
        }
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&t| (std::cmp::Reverse(tensors[t].len), t));
    let mut slot_of = vec![usize::MAX; n];
    let mut members: Vec<Vec<usize>> = vec![];
    for t in order {
        let fits = |slot: &Vec<usize>| slot.iter().all(|&u| last[u] < def[t] || last[t] < def[u]);
        match members.iter().position(fits) {
            Some(s) => {
                members[s].push(t);
                slot_of[t] = s;
            }
            None => {
                members.push(vec![t]);
                slot_of[t] = members.len() - 1;
            }
        }
    }
    let slot_len = members
        .iter()
        .map(|m| m.iter().map(|&t| tensors[t].len).max().unwrap_or(0))
        .collect();
    (slot_of, slot_len)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::conv2d::DropoutMode;
    use std::collections::BTreeSet;

    fn settings(sites: &[u32]) -> DropoutSettings {
        DropoutSettings {
            variant: "test".into(),
            sites: sites.iter().copied().collect::<BTreeSet<_>>(),
            p: 0.3,
            mode: DropoutMode::Element,
        }
    }

    /// No two tensors that are alive at the same op share a slot.
    fn check_no_overlap(plan: &Plan) {
        let n = plan.tensors.len();
        let mut def = vec![0usize; n];
        let mut last = vec![0usize; n];
        for (i, op) in plan.ops.iter().enumerate() {
            if let Some(o) = op.out {
                def[o] = i;
            }
            for t in op.inputs() {
                last[t] = last[t].max(i);
            }
        }
        for t in 0..n {
            if (t == 0 || def[t] < plan.repeat_from) && last[t] >= plan.repeat_from {
                last[t] = plan.ops.len();
            }
            assert!(plan.slot_len[plan.slot_of[t]] >= plan.tensors[t].len);
        }
        for a in 0..n {
            for b in a + 1..n {
                let overlap = def[a] <= last[b] && def[b] <= last[a];
                if overlap {
                    assert_ne!(
                        plan.slot_of[a], plan.slot_of[b],
                        "`{}` and `{}` share a slot while both live",
                        plan.tensors[a].name, plan.tensors[b].name
                    );
                }
            }
        }
    }

    #[test]
    fn plans_reuse_buffers_without_overlap() {
        for sites in [&[][..], &[0], &[16], &[17, 18], &[26]] {
            for repeat_all in [false, true] {
                let plan =
                    Plan::new(&Widths::PAPER, 192, 256, &settings(sites), repeat_all).unwrap();
                check_no_overlap(&plan);
            }
        }
    }

    #[test]
    fn prefix_ends_at_the_first_stochastic_site() {
        let none = Plan::new(&Widths::PAPER, 192, 256, &settings(&[]), false).unwrap();
        assert_eq!(none.first_stochastic, none.ops.len());
        assert_eq!(
            none.repeat_from,
            none.ops.len() - 1,
            "the head is always repeated"
        );
        let cenc = Plan::new(
            &Widths::PAPER,
            192,
            256,
            &settings(&(0..17).collect::<Vec<_>>()),
            false,
        )
        .unwrap();
        // The stem reads only the input: it runs once without its dropout, and the dropout op
        // after it is the first of the repeated ops.
        assert!(matches!(&cenc.ops[0].kind, OpKind::Conv { spec, .. } if spec.dropout.is_none()));
        assert!(matches!(
            &cenc.ops[1].kind,
            OpKind::Dropout { dropout, src, .. } if dropout.site == 0 && Some(*src) == cenc.ops[0].out
        ));
        assert_eq!(cenc.first_stochastic, 1);
        assert_eq!(cenc.repeat_from, 1);
        let stem_out = cenc.ops[1].out.unwrap();
        assert_eq!(cenc.tensors[stem_out].name, "enc.conv1");
        assert!(cenc.tensors[stem_out].per_sample);
        assert!(!cenc.tensors[cenc.ops[0].out.unwrap()].per_sample);
        // An ensemble runs every op per member: nothing is split.
        let whole = Plan::new(
            &Widths::PAPER,
            192,
            256,
            &settings(&(0..17).collect::<Vec<_>>()),
            true,
        )
        .unwrap();
        assert_eq!((whole.first_stochastic, whole.repeat_from), (0, 0));
        assert!(!whole.ops.iter().any(|o| matches!(o.kind, OpKind::Dropout { .. })));
        let cdec = Plan::new(
            &Widths::PAPER,
            192,
            256,
            &settings(&(17..27).collect::<Vec<_>>()),
            false,
        )
        .unwrap();
        let OpKind::Conv { weights, .. } = &cdec.ops[cdec.first_stochastic - 1].kind else {
            panic!()
        };
        assert_eq!(weights, "dec.upconv4");
        assert!(matches!(cdec.ops[cdec.first_stochastic].kind, OpKind::Dropout { .. }));
    }

    #[test]
    fn full_width_flops_match_the_issue() {
        // Issue 9: one pass at 192x256 is 6.41 GFLOP (encoder 3.55, decoder 2.86), counting
        // the convs only.
        let plan = Plan::new(&Widths::PAPER, 192, 256, &settings(&[]), false).unwrap();
        let conv_flops: u64 = plan
            .ops
            .iter()
            .filter(|o| matches!(o.kind, OpKind::Conv { .. }))
            .map(Op::flops)
            .sum();
        let head = 2 * 192 * 256 * 16 * 9 * 2;
        let gflop = (conv_flops + head) as f64 / 1e9;
        assert!((gflop - 6.41).abs() < 0.02, "{gflop} GFLOP");
    }

    #[test]
    fn bad_sizes_are_refused() {
        assert!(Plan::new(&Widths::PAPER, 100, 256, &settings(&[]), false).is_err());
        assert!(Plan::new(&Widths::PAPER, 32, 256, &settings(&[]), false).is_err());
    }
}

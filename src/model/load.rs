//! Reading a safetensors weight file into checked f32 tensors.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors};

use crate::model::{ConvTensor, ModelMeta, Widths};
use crate::{Error, Result};

/// Widths beyond this are refused as absurd.
const MAX_WIDTH: usize = 8192;

/// The weights of one network (one ensemble member), by conv name (`enc.conv1`,
/// `enc.layer2.0.downsample`, `dec.iconv0`, `dec.head0`, ...).
#[derive(Clone, Debug)]
pub struct NetWeights {
    pub convs: BTreeMap<String, ConvTensor>,
}

impl NetWeights {
    pub fn conv(&self, name: &str) -> Option<&ConvTensor> {
        self.convs.get(name)
    }

    pub fn param_count(&self) -> usize {
        self.convs.values().map(ConvTensor::param_count).sum()
    }
}

/// The bytes of models/demo_cenc.safetensors ([`Model::demo`]).
#[cfg(feature = "demo-model")]
pub const DEMO_MODEL: &[u8] = include_bytes!("../../models/demo_cenc.safetensors");

/// The name [`Model::demo`] gives the built-in model in messages and reports.
#[cfg(feature = "demo-model")]
pub const DEMO_MODEL_NAME: &str = "models/demo_cenc.safetensors (built in)";

/// A loaded, validated model file: metadata, widths and one weight set per member.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct Model {
    pub path: PathBuf,
    pub meta: ModelMeta,
    pub widths: Widths,
    pub(crate) members: Vec<NetWeights>,
    /// Size of the file in bytes.
    pub file_bytes: u64,
    /// The dtype the weights were stored in (widened to f32 when loaded).
    pub stored_dtype: StoredDtype,
}

/// The dtype a weight file stores its tensors in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum StoredDtype {
    F32,
    F16,
    /// Some tensors in each.
    Mixed,
}

impl std::fmt::Display for StoredDtype {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            StoredDtype::F32 => "F32",
            StoredDtype::F16 => "F16",
            StoredDtype::Mixed => "F16+F32",
        })
    }
}

impl Model {
    /// Loads and validates a weight file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes, path)
    }

    /// The shipped demo model (models/demo_cenc.safetensors: MC dropout, CEnc, the demo
    /// widths), built into the library with the `demo-model` feature so that it needs no file
    /// system (the CLI, the Python package and the browser build use it).
    #[cfg(feature = "demo-model")]
    pub fn demo() -> Result<Self> {
        Self::from_bytes(DEMO_MODEL, std::path::Path::new(DEMO_MODEL_NAME))
    }

    /// Validates a weight file held in memory; `path` only names it in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let weights_err = |reason: String| Error::Weights {
            path: path.to_path_buf(),
            reason,
        };
        let (_, header) = SafeTensors::read_metadata(bytes)
            .map_err(|e| weights_err(format!("not a valid safetensors file: {e}")))?;
        let json = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get("bayesdepth"))
            .ok_or_else(|| {
                weights_err(
                    "no `bayesdepth` key in the safetensors metadata: not a bayesdepth model"
                        .into(),
                )
            })?;
        let meta = ModelMeta::parse(json).map_err(weights_err)?;
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| weights_err(format!("not a valid safetensors file: {e}")))?;

        let prefixes: Vec<String> = if meta.members > 1 {
            (0..meta.members).map(|i| format!("member.{i}.")).collect()
        } else {
            vec![String::new()]
        };
        let reader = Reader { st: &st, path };
        let mut members = Vec::with_capacity(prefixes.len());
        let mut widths = None;
        let mut dtypes = std::collections::BTreeSet::new();
        for prefix in &prefixes {
            let w = reader.widths(prefix)?;
            if let Some(first) = widths {
                if first != w {
                    return Err(weights_err(format!(
                        "ensemble member `{prefix}` has widths {w:?}, member 0 has {first:?}: members must share an architecture"
                    )));
                }
            }
            widths = Some(w);
            members.push(reader.member(prefix, &w, &mut dtypes)?);
        }
        // Every tensor in the file must belong to some member.
        let expected: usize = members.iter().map(|m| 2 * m.convs.len()).sum();
        if st.len() != expected {
            let known: std::collections::BTreeSet<String> = prefixes
                .iter()
                .zip(&members)
                .flat_map(|(p, m)| {
                    m.convs
                        .keys()
                        .flat_map(move |k| [format!("{p}{k}.weight"), format!("{p}{k}.bias")])
                })
                .collect();
            let extra = st
                .names()
                .into_iter()
                .find(|n| !known.contains(*n))
                .unwrap_or("?")
                .to_string();
            return Err(Error::Tensor {
                path: path.to_path_buf(),
                tensor: extra,
                expected: "no such tensor in a resnet18-unet (docs/weights_format.md)".into(),
                got: "a tensor of that name".into(),
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            meta,
            widths: widths.ok_or_else(|| weights_err("no members".into()))?,
            members,
            file_bytes: bytes.len() as u64,
            stored_dtype: match (dtypes.contains("F16"), dtypes.contains("F32")) {
                (true, true) => StoredDtype::Mixed,
                (true, false) => StoredDtype::F16,
                _ => StoredDtype::F32,
            },
        })
    }

    /// Parameters of one member.
    pub fn param_count(&self) -> usize {
        self.members.first().map_or(0, NetWeights::param_count)
    }

    /// Number of ensemble members the file holds (1 for an MC dropout model).
    pub fn member_count(&self) -> usize {
        self.members.len()
    }

    /// Keeps the first `n` members and drops the rest, so that an ensemble of 1 to N members
    /// can be run from one file of N. `n` must be between 1 and [`Model::member_count`].
    pub fn keep_members(&mut self, n: usize) -> Result<()> {
        if n == 0 || n > self.members.len() {
            return Err(Error::invalid(
                format!("keeping {n} member(s) of `{}`", self.path.display()),
                format!(
                    "the file holds {} member(s); keep between 1 and that many",
                    self.members.len()
                ),
            ));
        }
        self.members.truncate(n);
        Ok(())
    }

    /// Every member's weights (tests and benchmarks).
    #[cfg(feature = "internals")]
    pub fn members(&self) -> &[NetWeights] {
        &self.members
    }

    /// Every member's weights, to change (tests).
    #[cfg(feature = "internals")]
    pub fn members_mut(&mut self) -> &mut [NetWeights] {
        &mut self.members
    }
}

/// The conv layers of a resnet18-unet with widths `w`: (name, c_out, c_in, k).
pub fn conv_layout(w: &Widths) -> Vec<(String, u32, u32, u32)> {
    crate::arch::Network::new(w)
        .convs()
        .into_iter()
        .map(|c| (c.name.clone(), c.c_out, c.c_in, c.k))
        .collect()
}

struct Reader<'a, 'd> {
    st: &'a SafeTensors<'d>,
    path: &'a Path,
}

impl Reader<'_, '_> {
    fn tensor_err(
        &self,
        tensor: &str,
        expected: impl Into<String>,
        got: impl Into<String>,
    ) -> Error {
        Error::Tensor {
            path: self.path.to_path_buf(),
            tensor: tensor.to_string(),
            expected: expected.into(),
            got: got.into(),
        }
    }

    fn shape(&self, name: &str) -> Result<Vec<usize>> {
        self.st
            .tensor(name)
            .map(|t| t.shape().to_vec())
            .map_err(|_| self.tensor_err(name, "a tensor of that name", "none"))
    }

    /// Output channels of a 4-D weight, the width it defines.
    fn width_of(&self, name: &str) -> Result<u32> {
        let s = self.shape(name)?;
        if s.len() != 4 || s[0] == 0 || s[0] > MAX_WIDTH {
            return Err(self.tensor_err(
                name,
                format!("shape [C, _, _, _] with 1 <= C <= {MAX_WIDTH}"),
                format!("{s:?}"),
            ));
        }
        Ok(s[0] as u32)
    }

    fn widths(&self, prefix: &str) -> Result<Widths> {
        let mut enc = [
            self.width_of(&format!("{prefix}enc.conv1.weight"))?,
            0,
            0,
            0,
            0,
        ];
        for (l, e) in enc.iter_mut().enumerate().skip(1) {
            *e = self.width_of(&format!("{prefix}enc.layer{l}.0.conv1.weight"))?;
        }
        let mut dec = [0; 5];
        for (i, d) in dec.iter_mut().enumerate() {
            *d = self.width_of(&format!("{prefix}dec.upconv{i}.weight"))?;
        }
        Ok(Widths { enc, dec })
    }

    fn member(
        &self,
        prefix: &str,
        w: &Widths,
        dtypes: &mut std::collections::BTreeSet<String>,
    ) -> Result<NetWeights> {
        let mut convs = BTreeMap::new();
        for (name, c_out, c_in, k) in conv_layout(w) {
            let weight_name = format!("{prefix}{name}.weight");
            let bias_name = format!("{prefix}{name}.bias");
            let weight = self.read(&weight_name, &[c_out, c_in, k, k], dtypes)?;
            let bias = self.read(&bias_name, &[c_out], dtypes)?;
            convs.insert(
                name,
                ConvTensor {
                    c_out,
                    c_in,
                    k,
                    weight,
                    bias,
                },
            );
        }
        Ok(NetWeights { convs })
    }

    fn read(
        &self,
        name: &str,
        shape: &[u32],
        dtypes: &mut std::collections::BTreeSet<String>,
    ) -> Result<Vec<f32>> {
        let view = self
            .st
            .tensor(name)
            .map_err(|_| self.tensor_err(name, format!("a tensor of shape {shape:?}"), "none"))?;
        let want: Vec<usize> = shape.iter().map(|&s| s as usize).collect();
        if view.shape() != want.as_slice() {
            return Err(self.tensor_err(
                name,
                format!("shape {want:?}"),
                format!("shape {:?}", view.shape()),
            ));
        }
        let data = view.data();
        let values: Vec<f32> = match view.dtype() {
            Dtype::F32 => data
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            Dtype::F16 => data
                .chunks_exact(2)
                .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
            other => {
                return Err(self.tensor_err(name, "dtype F32 or F16", format!("dtype {other:?}")))
            }
        };
        dtypes.insert(format!("{:?}", view.dtype()));
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(self.tensor_err(
                name,
                "finite values",
                format!("{} at flat index {i}", values[i]),
            ));
        }
        Ok(values)
    }
}

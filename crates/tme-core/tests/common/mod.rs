//! Test-only helpers: write model files as bytes with the safetensors serializer, from
//! factors chosen by the test (random, from a seed), so tests can build valid files and
//! files with exactly one defect.
#![allow(dead_code)]

use std::collections::{BTreeMap, HashMap};

use safetensors::{serialize, tensor::TensorView, Dtype};

/// One tensor to write: raw little-endian bytes, so tests can also write wrong dtypes.
#[derive(Clone, Debug)]
pub struct Tensor {
    pub name: String,
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub bytes: Vec<u8>,
}

pub fn f64_tensor(name: &str, shape: &[usize], values: &[f64]) -> Tensor {
    assert_eq!(shape.iter().product::<usize>(), values.len(), "{name}");
    Tensor {
        name: name.to_string(),
        dtype: Dtype::F64,
        shape: shape.to_vec(),
        bytes: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
    }
}

pub fn f32_tensor(name: &str, shape: &[usize], values: &[f32]) -> Tensor {
    Tensor {
        name: name.to_string(),
        dtype: Dtype::F32,
        shape: shape.to_vec(),
        bytes: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
    }
}

/// The content of a model file before serialization.
#[derive(Clone, Debug, Default)]
pub struct FileSpec {
    pub metadata: BTreeMap<String, String>,
    pub tensors: Vec<Tensor>,
}

impl FileSpec {
    pub fn to_bytes(&self) -> Vec<u8> {
        let views: Vec<(&str, TensorView<'_>)> = self
            .tensors
            .iter()
            .map(|t| {
                let view = TensorView::new(t.dtype, t.shape.clone(), &t.bytes).expect("view");
                (t.name.as_str(), view)
            })
            .collect();
        let metadata: HashMap<String, String> = self
            .metadata
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        serialize(views, Some(metadata)).expect("serialize")
    }

    pub fn set_meta(&mut self, key: &str, value: &str) -> &mut Self {
        self.metadata.insert(key.to_string(), value.to_string());
        self
    }

    pub fn remove_meta(&mut self, key: &str) -> &mut Self {
        assert!(self.metadata.remove(key).is_some(), "no key {key}");
        self
    }

    pub fn remove_tensor(&mut self, name: &str) -> &mut Self {
        let before = self.tensors.len();
        self.tensors.retain(|t| t.name != name);
        assert_eq!(self.tensors.len() + 1, before, "no tensor {name}");
        self
    }

    pub fn replace(&mut self, tensor: Tensor) -> &mut Self {
        let slot = self
            .tensors
            .iter_mut()
            .find(|t| t.name == tensor.name)
            .unwrap_or_else(|| panic!("no tensor {}", tensor.name));
        *slot = tensor;
        self
    }

    pub fn push(&mut self, tensor: Tensor) -> &mut Self {
        self.tensors.push(tensor);
        self
    }

    pub fn tensor(&self, name: &str) -> &Tensor {
        self.tensors
            .iter()
            .find(|t| t.name == name)
            .unwrap_or_else(|| panic!("no tensor {name}"))
    }

    /// The f64 values of a tensor.
    pub fn values(&self, name: &str) -> Vec<f64> {
        self.tensor(name)
            .bytes
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect()
    }

    /// Overwrites element `index` of an f64 tensor.
    pub fn set_value(&mut self, name: &str, index: usize, value: f64) -> &mut Self {
        let t = self
            .tensors
            .iter_mut()
            .find(|t| t.name == name)
            .expect("tensor");
        t.bytes[index * 8..index * 8 + 8].copy_from_slice(&value.to_le_bytes());
        self
    }
}

/// A small deterministic generator (xorshift64*), values uniform in [-1, 1).
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
    pub fn vec(&mut self, n: usize) -> Vec<f64> {
        (0..n).map(|_| self.uniform()).collect()
    }
}

/// What model to generate.
#[derive(Clone, Debug)]
pub struct Spec {
    pub kind: &'static str,
    pub input_shape: Vec<usize>,
    /// Experts (tme) or classes (tlr); ignored (1) for trr.
    pub n_experts: usize,
    /// Ignored (0) for tlr.
    pub n_outputs: usize,
    pub gate_rank: usize,
    /// One per expert (tme), one for trr.
    pub expert_ranks: Vec<usize>,
    pub mean: bool,
    /// For trr only: whether to write the optional covariance.
    pub trr_covariance: bool,
    pub seed: u64,
}

impl Spec {
    /// The tme model used by many tests: input 2 x 3, K = 2, D_out = 2, ranks 1 and 2.
    pub fn small_tme() -> Spec {
        Spec {
            kind: "tme",
            input_shape: vec![2, 3],
            n_experts: 2,
            n_outputs: 2,
            gate_rank: 2,
            expert_ranks: vec![1, 2],
            mean: true,
            trr_covariance: false,
            seed: 7,
        }
    }

    pub fn k(&self) -> usize {
        if self.kind == "trr" {
            1
        } else {
            self.n_experts
        }
    }

    pub fn d_out(&self) -> usize {
        if self.kind == "tlr" {
            0
        } else {
            self.n_outputs
        }
    }

    pub fn n_inputs(&self) -> usize {
        self.input_shape.iter().product()
    }
}

/// A random symmetric positive definite matrix: A A^T / n + 0.5 I.
fn random_spd(rng: &mut Rng, n: usize) -> Vec<f64> {
    let a = rng.vec(n * n);
    let mut s = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            let mut v: f64 = (0..n).map(|t| a[i * n + t] * a[j * n + t]).sum();
            v /= n as f64;
            if i == j {
                v += 0.5;
            }
            s[i * n + j] = v;
        }
    }
    s
}

/// A valid model file for `spec`, with random factors in [-1, 1).
pub fn model_file(spec: &Spec) -> FileSpec {
    let mut rng = Rng::new(spec.seed);
    let k = spec.k();
    let d_out = spec.d_out();
    let shape = &spec.input_shape;
    let mut f = FileSpec::default();
    f.set_meta("format", "tme")
        .set_meta("format_version", "1")
        .set_meta("model", spec.kind)
        .set_meta(
            "input_shape",
            &format!(
                "[{}]",
                shape
                    .iter()
                    .map(|d| d.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )
        .set_meta("n_experts", &k.to_string())
        .set_meta("n_outputs", &d_out.to_string())
        .set_meta("producer", "tme tests")
        .set_meta("params", "{\"lambda\": 0.1}");
    if spec.kind == "tlr" {
        let labels: Vec<String> = (0..k).map(|c| format!("\"class {c}\"")).collect();
        f.set_meta("classes", &format!("[{}]", labels.join(", ")));
    }
    if spec.mean {
        f.push(f64_tensor("input.mean", shape, &rng.vec(spec.n_inputs())));
    }
    if spec.kind != "trr" {
        f.push(f64_tensor("gate.bias", &[k], &rng.vec(k)));
        for (d, &dim) in shape.iter().enumerate() {
            let n = k * spec.gate_rank * dim;
            f.push(f64_tensor(
                &format!("gate.factor.{d}"),
                &[k, spec.gate_rank, dim],
                &rng.vec(n),
            ));
        }
    }
    if spec.kind != "tlr" {
        for e in 0..k {
            let rank = spec.expert_ranks[e];
            f.push(f64_tensor(
                &format!("expert.{e}.bias"),
                &[d_out],
                &rng.vec(d_out),
            ));
            for (d, &dim) in shape.iter().enumerate() {
                let n = d_out * rank * dim;
                f.push(f64_tensor(
                    &format!("expert.{e}.factor.{d}"),
                    &[d_out, rank, dim],
                    &rng.vec(n),
                ));
            }
            if spec.kind == "tme" || spec.trr_covariance {
                let s = random_spd(&mut rng, d_out);
                f.push(f64_tensor(
                    &format!("expert.{e}.covariance"),
                    &[d_out, d_out],
                    &s,
                ));
            }
        }
    }
    f
}

/// |a - b| <= rtol * max(|a|, |b|, floor): relative, with an absolute floor.
pub fn close(a: f64, b: f64, rtol: f64, floor: f64) -> bool {
    (a - b).abs() <= rtol * a.abs().max(b.abs()).max(floor)
}

pub fn assert_all_close(what: &str, got: &[f64], want: &[f64], rtol: f64, floor: f64) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            close(*g, *w, rtol, floor),
            "{what}[{i}]: got {g}, want {w} (rtol {rtol})"
        );
    }
}

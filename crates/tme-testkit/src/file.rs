//! The content of a model file (metadata and tensors) and its one byte encoder.

use std::collections::{BTreeMap, HashMap};

use safetensors::{serialize, tensor::TensorView, Dtype};

/// One tensor to write: raw little-endian bytes, so that a test can also write a wrong
/// dtype or a byte size that does not fit the shape.
#[derive(Clone, Debug)]
pub struct Tensor {
    /// The tensor's name in the file, e.g. `expert.0.factor.1`.
    pub name: String,
    /// The dtype written in the header.
    pub dtype: Dtype,
    /// The shape written in the header.
    pub shape: Vec<usize>,
    /// The data, little-endian.
    pub bytes: Vec<u8>,
}

/// An F64 tensor of `shape` holding `values` (C order).
///
/// # Panics
///
/// If the number of values is not the product of the shape.
pub fn f64_tensor(name: &str, shape: &[usize], values: &[f64]) -> Tensor {
    assert_eq!(
        shape.iter().product::<usize>(),
        values.len(),
        "tensor {name}: shape {shape:?}"
    );
    Tensor {
        name: name.to_string(),
        dtype: Dtype::F64,
        shape: shape.to_vec(),
        bytes: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
    }
}

/// An F32 tensor (a dtype format v1 refuses), of any shape and values.
pub fn f32_tensor(name: &str, shape: &[usize], values: &[f32]) -> Tensor {
    Tensor {
        name: name.to_string(),
        dtype: Dtype::F32,
        shape: shape.to_vec(),
        bytes: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
    }
}

/// The content of a model file before it is encoded: string metadata and tensors.
#[derive(Clone, Debug, Default)]
pub struct FileSpec {
    /// The `__metadata__` entries.
    pub metadata: BTreeMap<String, String>,
    /// The tensors, in any order (the serializer sorts them).
    pub tensors: Vec<Tensor>,
}

impl FileSpec {
    /// A file with the six required metadata keys of format v1 (`format`,
    /// `format_version`, `model`, `input_shape`, `n_experts`, `n_outputs`) and no tensor.
    pub fn new(kind: &str, input_shape: &[usize], n_experts: usize, n_outputs: usize) -> FileSpec {
        let dims: Vec<String> = input_shape.iter().map(usize::to_string).collect();
        let mut file = FileSpec::default();
        file.set_meta("format", "tme")
            .set_meta("format_version", "1")
            .set_meta("model", kind)
            .set_meta("input_shape", &format!("[{}]", dims.join(", ")))
            .set_meta("n_experts", &n_experts.to_string())
            .set_meta("n_outputs", &n_outputs.to_string());
        file
    }

    /// The file's bytes, written by the safetensors serializer (the library the Python
    /// writer and the reader use) with the JSON header's keys sorted, so that the same
    /// content gives the same bytes on every run (the serializer writes the metadata in
    /// the order of a `HashMap`).
    ///
    /// # Panics
    ///
    /// If a tensor's byte size does not fit its shape and dtype (the serializer
    /// refuses it; write such files by hand).
    pub fn to_bytes(&self) -> Vec<u8> {
        let views: Vec<(&str, TensorView<'_>)> = self
            .tensors
            .iter()
            .map(|t| {
                let view = TensorView::new(t.dtype, t.shape.clone(), &t.bytes)
                    .unwrap_or_else(|e| panic!("tensor {}: {e}", t.name));
                (t.name.as_str(), view)
            })
            .collect();
        let metadata: HashMap<String, String> = self.metadata.clone().into_iter().collect();
        let file = serialize(views, Some(metadata)).expect("serialize");
        sorted_header(&file)
    }

    /// Sets a metadata entry.
    pub fn set_meta(&mut self, key: &str, value: &str) -> &mut Self {
        self.metadata.insert(key.to_string(), value.to_string());
        self
    }

    /// Removes a metadata entry.
    ///
    /// # Panics
    ///
    /// If there is none.
    pub fn remove_meta(&mut self, key: &str) -> &mut Self {
        assert!(self.metadata.remove(key).is_some(), "no key {key}");
        self
    }

    /// Adds a tensor.
    pub fn push(&mut self, tensor: Tensor) -> &mut Self {
        self.tensors.push(tensor);
        self
    }

    /// Adds an F64 tensor (see [`f64_tensor`]).
    pub fn push_f64(&mut self, name: &str, shape: &[usize], values: &[f64]) -> &mut Self {
        self.push(f64_tensor(name, shape, values))
    }

    /// Removes the tensor called `name`.
    ///
    /// # Panics
    ///
    /// If there is none.
    pub fn remove_tensor(&mut self, name: &str) -> &mut Self {
        let before = self.tensors.len();
        self.tensors.retain(|t| t.name != name);
        assert_eq!(self.tensors.len() + 1, before, "no tensor {name}");
        self
    }

    /// Replaces the tensor of the same name.
    ///
    /// # Panics
    ///
    /// If there is none.
    pub fn replace(&mut self, tensor: Tensor) -> &mut Self {
        let slot = self.tensor_mut(&tensor.name);
        *slot = tensor;
        self
    }

    /// The tensor called `name`.
    ///
    /// # Panics
    ///
    /// If there is none.
    pub fn tensor(&self, name: &str) -> &Tensor {
        self.tensors
            .iter()
            .find(|t| t.name == name)
            .unwrap_or_else(|| panic!("no tensor {name}"))
    }

    fn tensor_mut(&mut self, name: &str) -> &mut Tensor {
        self.tensors
            .iter_mut()
            .find(|t| t.name == name)
            .unwrap_or_else(|| panic!("no tensor {name}"))
    }

    /// The values of an F64 tensor.
    pub fn values(&self, name: &str) -> Vec<f64> {
        self.tensor(name)
            .bytes
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect()
    }

    /// Overwrites element `index` (flat, C order) of an F64 tensor.
    pub fn set_value(&mut self, name: &str, index: usize, value: f64) -> &mut Self {
        let t = self.tensor_mut(name);
        t.bytes[index * 8..index * 8 + 8].copy_from_slice(&value.to_le_bytes());
        self
    }
}

/// The same file with its JSON header rewritten with sorted keys, padded with spaces to
/// a multiple of 8 bytes as the serializer pads it. The data is unchanged.
fn sorted_header(file: &[u8]) -> Vec<u8> {
    let (prefix, rest) = file.split_first_chunk::<8>().expect("header length");
    let n = usize::try_from(u64::from_le_bytes(*prefix)).expect("header length");
    let (header, data) = rest.split_at(n);
    let mut entries: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(header).expect("the serializer's header is JSON");
    // Through a BTreeMap: serde_json's own map keeps the insertion order (the
    // HashMap's) when any crate of the build enables its `preserve_order` feature.
    if let Some(metadata) = entries.remove("__metadata__") {
        let sorted: BTreeMap<String, String> =
            serde_json::from_value(metadata).expect("string metadata");
        let sorted = serde_json::to_value(sorted).expect("JSON");
        entries.insert("__metadata__".to_string(), sorted);
    }
    let mut text = serde_json::to_string(&entries).expect("JSON");
    while !text.len().is_multiple_of(8) {
        text.push(' ');
    }
    let mut out = Vec::with_capacity(8 + text.len() + data.len());
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(text.as_bytes());
    out.extend_from_slice(data);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_do_not_depend_on_the_metadata_order() {
        let mut file = FileSpec::new("trr", &[2, 3], 1, 1);
        for i in 0..20 {
            file.set_meta(&format!("key {i}"), "value");
        }
        file.push_f64("expert.0.bias", &[1], &[0.5]);
        let bytes = file.to_bytes();
        assert_eq!(bytes, file.clone().to_bytes());
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        assert!(n.is_multiple_of(8));
        let header = std::str::from_utf8(&bytes[8..8 + n]).unwrap();
        assert!(header.starts_with(r#"{"__metadata__":{"format":"tme","format_version":"1","#));
        assert_eq!(&bytes[8 + n..], &0.5f64.to_le_bytes());
    }

    #[test]
    fn edits_find_their_tensor() {
        let mut file = FileSpec::default();
        file.push_f64("a", &[2], &[1.0, 2.0]);
        file.set_value("a", 1, 5.0);
        assert_eq!(file.values("a"), [1.0, 5.0]);
        file.replace(f32_tensor("a", &[1], &[1.0]));
        assert_eq!(file.tensor("a").dtype, Dtype::F32);
        file.remove_tensor("a");
        assert!(file.tensors.is_empty());
    }
}

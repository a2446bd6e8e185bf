//! The malformed-file corpus shared with the Python suite (`tests/corpus/malformed` at
//! the repository root, written by `tests/corpus/make_malformed.py`): its files and the
//! error each must get, read from its `manifest.json`.

use std::path::PathBuf;

/// One file of the corpus and the error its manifest names.
pub struct CorpusFile {
    /// The file's name in the corpus folder.
    pub file: String,
    /// Its full path.
    pub path: PathBuf,
    /// Its bytes.
    pub bytes: Vec<u8>,
    /// The `FormatErrorKind` name the reader must report.
    pub kind: String,
    /// The tensor or key the error must name, if any.
    pub subject: Option<String>,
}

/// The corpus folder.
pub fn corpus_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/corpus/malformed")
}

/// Every file of the corpus, in the manifest's order. Panics (these are tests) when
/// the manifest or a file cannot be read, or when the corpus has fewer than 40 files.
pub fn malformed_corpus() -> Vec<CorpusFile> {
    let dir = corpus_dir();
    let manifest = std::fs::read_to_string(dir.join("manifest.json")).expect("manifest");
    let entries: serde_json::Value = serde_json::from_str(&manifest).expect("JSON");
    let entries = entries.as_array().expect("a list");
    assert!(
        entries.len() >= 40,
        "the corpus has {} files",
        entries.len()
    );
    entries
        .iter()
        .map(|e| {
            let file = e["file"].as_str().expect("file").to_string();
            let path = dir.join(&file);
            let bytes = std::fs::read(&path).expect("corpus file");
            CorpusFile {
                file,
                path,
                bytes,
                kind: e["kind"].as_str().expect("kind").to_string(),
                subject: e["subject"].as_str().map(str::to_string),
            }
        })
        .collect()
}

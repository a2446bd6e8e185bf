//! The malformed-file corpus shared with the Python suite (tests/corpus/malformed at the
//! repository root, written by tests/corpus/make_malformed.py): every file must be
//! refused with the error kind and subject its manifest names, by `Model::from_bytes`,
//! `Model::load` and `ModelFile::from_bytes` alike.

use std::path::PathBuf;

use tme_core::{Error, Model, ModelFile};

fn corpus_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/corpus/malformed")
}

fn kind_and_subject(result: Result<(), Error>) -> Option<(String, Option<String>)> {
    match result {
        Err(Error::Format(e)) => {
            Some((e.kind().name().to_string(), e.subject().map(str::to_string)))
        }
        _ => None,
    }
}

#[test]
fn every_corpus_file_gets_its_listed_error() {
    let dir = corpus_dir();
    let manifest = std::fs::read_to_string(dir.join("manifest.json")).expect("manifest");
    let entries: serde_json::Value = serde_json::from_str(&manifest).expect("JSON");
    let entries = entries.as_array().expect("a list");
    assert!(
        entries.len() >= 40,
        "the corpus has {} files",
        entries.len()
    );
    for entry in entries {
        let file = entry["file"].as_str().expect("file");
        let expected = (
            entry["kind"].as_str().expect("kind").to_string(),
            entry["subject"].as_str().map(str::to_string),
        );
        let path = dir.join(file);
        let bytes = std::fs::read(&path).expect("corpus file");
        let verdicts = [
            kind_and_subject(Model::from_bytes(&bytes).map(drop)),
            kind_and_subject(Model::load(&path).map(drop)),
            kind_and_subject(ModelFile::from_bytes(&bytes).map(drop)),
        ];
        for verdict in verdicts {
            assert_eq!(verdict.as_ref(), Some(&expected), "{file}");
        }
    }
}

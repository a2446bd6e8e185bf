//! The malformed-file corpus shared with the Python suite (tests/corpus/malformed at the
//! repository root, written by tests/corpus/make_malformed.py): every file must be
//! refused with the error kind and subject its manifest names, by `Model::from_bytes`,
//! `Model::load` and `ModelFile::from_bytes` alike.

use tme_core::{Error, Model, ModelFile};
use tme_testkit::malformed_corpus;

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
    for entry in malformed_corpus() {
        let expected = (entry.kind.clone(), entry.subject.clone());
        let verdicts = [
            kind_and_subject(Model::from_bytes(&entry.bytes).map(drop)),
            kind_and_subject(Model::load(&entry.path).map(drop)),
            kind_and_subject(ModelFile::from_bytes(&entry.bytes).map(drop)),
        ];
        for verdict in verdicts {
            assert_eq!(verdict.as_ref(), Some(&expected), "{}", entry.file);
        }
    }
}

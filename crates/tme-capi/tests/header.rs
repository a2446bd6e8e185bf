//! include/tme.h is what cbindgen generates from src/lib.rs with cbindgen.toml: this
//! test generates the header again and fails if the committed file differs, and checks
//! that it holds the declarations of the ABI (issue 14) word for word, up to spacing.
//!
//! After a change of the ABI, regenerate the header with
//! `TME_BLESS_HEADER=1 cargo test -p tme-capi --test header`.

use std::path::{Path, PathBuf};

fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn generate() -> String {
    let dir = crate_dir();
    let config = cbindgen::Config::from_file(dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let bindings = cbindgen::Builder::new()
        .with_config(config)
        .with_src(dir.join("src/lib.rs"))
        .generate()
        .expect("cbindgen generates the header");
    let mut out = Vec::new();
    bindings.write(&mut out);
    String::from_utf8(out).expect("UTF-8 header")
}

fn header_path() -> PathBuf {
    crate_dir().join("include/tme.h")
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn the_committed_header_is_the_generated_one() {
    let generated = generate();
    let path = header_path();
    if std::env::var_os("TME_BLESS_HEADER").is_some() {
        std::fs::write(&path, &generated).expect("write include/tme.h");
    }
    let committed = read(&path);
    if committed != generated {
        let line = committed
            .lines()
            .zip(generated.lines())
            .position(|(a, b)| a != b)
            .unwrap_or_else(|| committed.lines().count().min(generated.lines().count()));
        panic!(
            "include/tme.h differs from what cbindgen generates from src/lib.rs (first at line \
             {}); regenerate it with `TME_BLESS_HEADER=1 cargo test -p tme-capi --test header`\n\
             --- generated ---\n{generated}",
            line + 1
        );
    }
}

/// The header with comments removed and every run of whitespace one space.
fn normalized(text: &str) -> String {
    let mut out = String::new();
    let mut rest = text;
    while let Some(start) = rest.find("/*") {
        out.push_str(&rest[..start]);
        let end = rest[start..].find("*/").expect("closed comment") + start + 2;
        rest = &rest[end..];
    }
    out.push_str(rest);
    let no_line_comments: Vec<&str> = out
        .lines()
        .map(|l| l.find("//").map_or(l, |i| &l[..i]))
        .collect();
    let joined = no_line_comments.join(" ");
    let spaced = joined
        .replace('(', " ( ")
        .replace(')', " ) ")
        .replace(',', " , ")
        .replace(';', " ; ")
        .replace('*', " * ")
        .replace('{', " { ")
        .replace('}', " } ");
    // cbindgen writes a parameter's type as `struct TmePredictor *`, the same C type as
    // the issue's `TmePredictor *` (the typedef names the tagged struct): the keyword is
    // dropped everywhere but after `typedef`.
    let mut tokens: Vec<&str> = Vec::new();
    for t in spaced.split_whitespace() {
        if t == "struct" && tokens.last() != Some(&"typedef") {
            continue;
        }
        tokens.push(t);
    }
    tokens.join(" ")
}

#[test]
fn the_header_declares_the_abi_of_issue_14() {
    let header = normalized(&read(&header_path()));
    let declarations = [
        "typedef struct TmePredictor TmePredictor;",
        "typedef struct TmeController TmeController;",
        "typedef struct TmeCommand { double arm_velocity; double hand_rate; double hand_posture; \
         int32_t hold; int32_t valid; uint32_t flags; } TmeCommand;",
        "int32_t tme_predictor_load(const char *path, TmePredictor **out);",
        "int32_t tme_predictor_from_bytes(const uint8_t *data, size_t len, TmePredictor **out);",
        "size_t tme_predictor_n_inputs(const TmePredictor *p);",
        "size_t tme_predictor_n_outputs(const TmePredictor *p);",
        "int32_t tme_predictor_predict(TmePredictor *p, const double *x, size_t n_x, double *out, \
         size_t n_out);",
        "void tme_predictor_free(TmePredictor *p);",
        "int32_t tme_controller_new(const uint8_t *model, size_t model_len, \
         const char *config_json, TmeController **out);",
        "int32_t tme_controller_step(TmeController *c, const double *frame, size_t n, \
         int32_t contact, TmeCommand *out);",
        "void tme_controller_free(TmeController *c);",
        "const char *tme_last_error_message(void);",
        "#define TME_OK 0",
        "#define TME_E_NULL -1",
        "#define TME_E_LENGTH -2",
        "#define TME_E_NON_FINITE -3",
        "#define TME_E_OVERFLOW -4",
        "#define TME_E_IO -5",
        "#define TME_E_FORMAT -6",
        "#define TME_E_CONFIG -7",
        "#define TME_E_UNSUPPORTED -8",
        "#define TME_E_ARGUMENT -9",
        "#define TME_E_INTERNAL -10",
        "#include <stddef.h>",
        "#include <stdint.h>",
    ];
    for d in declarations {
        let want = normalized(d);
        assert!(
            header.contains(&want),
            "include/tme.h lacks `{d}`\nnormalized header: {header}"
        );
    }
}

#[test]
fn the_normalization_sees_a_changed_declaration() {
    // The check above must be able to fail: a changed type is not found.
    let header = normalized("int32_t tme_f(const double *x, size_t n);");
    assert!(header.contains(&normalized("int32_t tme_f(const double * x, size_t  n);")));
    assert!(!header.contains(&normalized("int32_t tme_f(const double *x, uintptr_t n);")));
    let typed = normalized("typedef struct T { int a; } T; void f(struct T *t);");
    assert!(typed.contains(&normalized("void f(T *t);")));
    assert!(typed.contains("typedef struct T {"));
    assert!(!typed.contains(&normalized("typedef T {")));
}

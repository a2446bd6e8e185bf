//! What the module-graph test reads in a Rust source file: its `use` declarations
//! (expanded, one path per name), the paths its code uses, its inline modules. A small
//! lexer, not a parser: comments, string and char literals and `#[cfg(test)]` items are
//! dropped first.

/// The char at `i`, or NUL past the end.
fn at(c: &[char], i: usize) -> char {
    c.get(i).copied().unwrap_or('\0')
}

/// The source without comments, with every string and char literal emptied.
fn strip_comments_and_literals(src: &str) -> String {
    let c: Vec<char> = src.chars().collect();
    let mut out = String::with_capacity(src.len());
    let mut i = 0;
    while i < c.len() {
        if c[i] == '/' && at(&c, i + 1) == '/' {
            while i < c.len() && c[i] != '\n' {
                i += 1;
            }
        } else if c[i] == '/' && at(&c, i + 1) == '*' {
            let mut depth = 0;
            while i < c.len() {
                if c[i] == '/' && at(&c, i + 1) == '*' {
                    depth += 1;
                    i += 2;
                } else if c[i] == '*' && at(&c, i + 1) == '/' {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
            out.push(' ');
        } else if (c[i] == 'r' || (c[i] == 'b' && at(&c, i + 1) == 'r'))
            && !c[..i]
                .last()
                .is_some_and(|p| p.is_alphanumeric() || *p == '_')
            && {
                let start = if c[i] == 'b' { i + 2 } else { i + 1 };
                let hashes = c[start..].iter().take_while(|&&h| h == '#').count();
                c.get(start + hashes) == Some(&'"')
            }
        {
            // Raw string: r"..", r#".."#, br#".."#.
            let start = if c[i] == 'b' { i + 2 } else { i + 1 };
            let hashes = c[start..].iter().take_while(|&&h| h == '#').count();
            i = start + hashes + 1;
            loop {
                if i >= c.len() {
                    break;
                }
                if c[i] == '"'
                    && c[i + 1..]
                        .iter()
                        .take(hashes)
                        .filter(|&&h| h == '#')
                        .count()
                        == hashes
                {
                    i += 1 + hashes;
                    break;
                }
                i += 1;
            }
            out.push_str("\"\"");
        } else if c[i] == '"' {
            i += 1;
            while i < c.len() && c[i] != '"' {
                i += if c[i] == '\\' { 2 } else { 1 };
            }
            i += 1;
            out.push_str("\"\"");
        } else if c[i] == '\'' && (at(&c, i + 1) == '\\' || at(&c, i + 2) == '\'') {
            // A char literal ('a', '\n', '\u{1F600}'); otherwise a lifetime.
            i += 1;
            while i < c.len() && c[i] != '\'' {
                i += if c[i] == '\\' { 2 } else { 1 };
            }
            i += 1;
            out.push_str("' '");
        } else {
            out.push(c[i]);
            i += 1;
        }
    }
    out
}

#[derive(Debug, Clone, PartialEq)]
enum Token {
    Ident(String),
    PathSep,
    Punct(char),
}

fn tokenize(code: &str) -> Vec<Token> {
    let c: Vec<char> = code.chars().collect();
    let mut tokens = Vec::new();
    let mut i = 0;
    while i < c.len() {
        if c[i].is_alphabetic() || c[i] == '_' {
            let start = i;
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_') {
                i += 1;
            }
            tokens.push(Token::Ident(c[start..i].iter().collect()));
        } else if c[i] == ':' && c.get(i + 1) == Some(&':') {
            tokens.push(Token::PathSep);
            i += 2;
        } else if c[i].is_whitespace() {
            i += 1;
        } else if c[i].is_ascii_digit() {
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_' || c[i] == '.') {
                i += 1;
            }
        } else {
            tokens.push(Token::Punct(c[i]));
            i += 1;
        }
    }
    tokens
}

fn is_ident(t: Option<&Token>, name: &str) -> bool {
    matches!(t, Some(Token::Ident(s)) if s == name)
}

/// Index just past the item starting at `i`: through its `;`, or through the `}`
/// matching its first `{` if that comes first.
fn item_end(tokens: &[Token], mut i: usize) -> usize {
    let mut depth = 0usize;
    while i < tokens.len() {
        match tokens[i] {
            Token::Punct(';') if depth == 0 => return i + 1,
            Token::Punct('{') => depth += 1,
            Token::Punct('}') => {
                depth = depth.saturating_sub(1);
                if depth == 0 {
                    return i + 1;
                }
            }
            _ => {}
        }
        i += 1;
    }
    tokens.len()
}

/// The tokens without `#[cfg(test)]` items.
fn strip_test_items(tokens: Vec<Token>) -> Vec<Token> {
    let cfg_test = [
        Token::Punct('#'),
        Token::Punct('['),
        Token::Ident("cfg".into()),
        Token::Punct('('),
        Token::Ident("test".into()),
        Token::Punct(')'),
        Token::Punct(']'),
    ];
    let mut out = Vec::with_capacity(tokens.len());
    let mut i = 0;
    while i < tokens.len() {
        if tokens[i..].starts_with(&cfg_test) {
            i = item_end(&tokens, i + cfg_test.len());
        } else {
            out.push(tokens[i].clone());
            i += 1;
        }
    }
    out
}

/// A `use` declaration, expanded to one path per imported name: (visibility is `pub`
/// in some form, the path as written, the name it binds or `None` for a glob).
#[derive(Debug)]
pub struct Import {
    pub public: bool,
    pub path: Vec<String>,
    pub binds: Option<String>,
}

/// Expands a use tree (`a::b::{c, d as e, self, f::*}`) from `tokens[*i]` on.
fn expand_tree(
    tokens: &[Token],
    i: &mut usize,
    prefix: &[String],
    public: bool,
    out: &mut Vec<Import>,
) {
    let mut path = prefix.to_vec();
    loop {
        match tokens.get(*i) {
            Some(Token::Ident(s)) => {
                path.push(s.clone());
                *i += 1;
            }
            Some(Token::Punct('*')) => {
                *i += 1;
                out.push(Import {
                    public,
                    path,
                    binds: None,
                });
                return;
            }
            Some(Token::Punct('{')) => {
                *i += 1;
                loop {
                    match tokens.get(*i) {
                        Some(Token::Punct('}')) => {
                            *i += 1;
                            return;
                        }
                        Some(Token::Punct(',')) => *i += 1,
                        None => return,
                        _ => expand_tree(tokens, i, &path, public, out),
                    }
                }
            }
            _ => return,
        }
        if tokens.get(*i) == Some(&Token::PathSep) {
            *i += 1;
            continue;
        }
        let mut binds = path.last().cloned();
        if is_ident(tokens.get(*i), "as") {
            if let Some(Token::Ident(alias)) = tokens.get(*i + 1) {
                binds = Some(alias.clone());
            }
            *i += 2;
        }
        if path.last().map(String::as_str) == Some("self") {
            path.pop();
            if binds.as_deref() == Some("self") {
                binds = path.last().cloned();
            }
        }
        out.push(Import {
            public,
            path,
            binds,
        });
        return;
    }
}

/// One module as the analysis sees it.
#[derive(Debug, Default)]
pub struct Module {
    pub imports: Vec<Import>,
    /// Paths used in code (outside `use` declarations), two segments or more.
    pub paths: Vec<Vec<String>>,
    /// Names of modules declared inline (`mod x { ... }`), which the graph refuses.
    pub inline_modules: Vec<String>,
}

pub fn analyse(code: &str) -> Module {
    let tokens = strip_test_items(tokenize(&strip_comments_and_literals(code)));
    let mut m = Module::default();
    let mut i = 0;
    while i < tokens.len() {
        if is_ident(tokens.get(i), "use") {
            let public = i > 0
                && (is_ident(tokens.get(i - 1), "pub")
                    || tokens.get(i - 1) == Some(&Token::Punct(')'))
                        && tokens[..i]
                            .iter()
                            .rev()
                            .take(6)
                            .any(|t| is_ident(Some(t), "pub")));
            i += 1;
            expand_tree(&tokens, &mut i, &[], public, &mut m.imports);
            continue;
        }
        if is_ident(tokens.get(i), "mod") {
            if let (Some(Token::Ident(name)), Some(Token::Punct('{'))) =
                (tokens.get(i + 1), tokens.get(i + 2))
            {
                m.inline_modules.push(name.clone());
            }
        }
        let starts_path = matches!(tokens.get(i), Some(Token::Ident(_)))
            && tokens.get(i + 1) == Some(&Token::PathSep)
            && (i == 0 || tokens[i - 1] != Token::PathSep);
        if starts_path {
            let mut path = Vec::new();
            while let Some(Token::Ident(s)) = tokens.get(i) {
                path.push(s.clone());
                if tokens.get(i + 1) != Some(&Token::PathSep) {
                    i += 1;
                    break;
                }
                i += 2;
            }
            m.paths.push(path);
            continue;
        }
        i += 1;
    }
    m
}

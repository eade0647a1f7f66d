//! The expression language: a lexer and a precedence-climbing parser from
//! text to an [`Ast`] whose nodes keep their byte span, so every later error
//! can point at the column it is about.
//!
//! ```text
//! expr    := cmp
//! cmp     := sum (("<" | "<=" | ">" | ">=" | "==" | "!=") sum)?
//! sum     := product (("+" | "-") product)*
//! product := unary (("*" | "/") unary)*
//! unary   := "-" unary | power
//! power   := atom ("^" unary)?            right-associative: -x^2 = -(x^2), 2^-1 works
//! atom    := number | name | name "(" expr ("," expr)* ")" | "(" expr ")"
//! ```

use std::fmt;

/// Longest expression text accepted, in bytes.
pub const MAX_EXPR_LEN: usize = 16 * 1024;
/// Deepest nesting accepted (parentheses, calls, operators), so that a
/// hostile text cannot overflow the parser's stack.
pub const MAX_DEPTH: usize = 64;

/// A byte range in the expression text.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Span {
    /// First byte.
    pub start: usize,
    /// One past the last byte.
    pub end: usize,
}

/// A parsed expression.
#[derive(Clone, Debug, PartialEq)]
pub struct Ast {
    /// What it is.
    pub kind: AstKind,
    /// Where it is.
    pub span: Span,
}

/// The kinds of expression nodes.
#[derive(Clone, Debug, PartialEq)]
pub enum AstKind {
    /// A number literal.
    Num(f64),
    /// A name: a state, control, parameter, definition, `t` or a constant.
    Name(String),
    /// −a.
    Neg(Box<Ast>),
    /// a op b.
    Bin(BinOp, Box<Ast>, Box<Ast>),
    /// name(args).
    Call(String, Vec<Ast>),
}

/// Binary operators.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BinOp {
    /// +
    Add,
    /// −
    Sub,
    /// ×
    Mul,
    /// ÷
    Div,
    /// ^
    Pow,
    /// <
    Lt,
    /// <=
    Le,
    /// >
    Gt,
    /// >=
    Ge,
    /// ==
    Eq,
    /// !=
    Ne,
}

/// A syntax error in one expression.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SyntaxError {
    /// What is wrong.
    pub message: String,
    /// Where.
    pub span: Span,
}

impl fmt::Display for SyntaxError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} at column {}", self.message, self.span.start + 1)
    }
}

#[derive(Clone, Debug, PartialEq)]
enum Tok {
    Num(f64),
    Name(String),
    Op(&'static str),
    LParen,
    RParen,
    Comma,
    End,
}

fn lex(text: &str) -> Result<Vec<(Tok, Span)>, SyntaxError> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        let start = i;
        if c.is_ascii_whitespace() {
            i += 1;
            continue;
        }
        let tok = if c.is_ascii_digit() || (c == b'.' && b.get(i + 1).is_some_and(u8::is_ascii_digit)) {
            while i < b.len() && (b[i].is_ascii_digit() || b[i] == b'.') {
                i += 1;
            }
            if i < b.len() && (b[i] == b'e' || b[i] == b'E') {
                let mut j = i + 1;
                if j < b.len() && (b[j] == b'+' || b[j] == b'-') {
                    j += 1;
                }
                if j < b.len() && b[j].is_ascii_digit() {
                    while j < b.len() && b[j].is_ascii_digit() {
                        j += 1;
                    }
                    i = j;
                }
            }
            let s = &text[start..i];
            let v: f64 = s.parse().map_err(|_| SyntaxError {
                message: format!("{s:?} is not a number"),
                span: Span { start, end: i },
            })?;
            if !v.is_finite() {
                return Err(SyntaxError {
                    message: format!("{s} overflows a 64-bit float"),
                    span: Span { start, end: i },
                });
            }
            Tok::Num(v)
        } else if c.is_ascii_alphabetic() || c == b'_' {
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                i += 1;
            }
            Tok::Name(text[start..i].to_string())
        } else {
            let two = text.get(i..i + 2).unwrap_or("");
            let op = match two {
                "<=" | ">=" | "==" | "!=" | "**" => Some(two),
                _ => None,
            };
            if let Some(op) = op {
                i += 2;
                Tok::Op(match op {
                    "<=" => "<=",
                    ">=" => ">=",
                    "==" => "==",
                    "!=" => "!=",
                    _ => "^",
                })
            } else {
                i += 1;
                match c {
                    b'+' => Tok::Op("+"),
                    b'-' => Tok::Op("-"),
                    b'*' => Tok::Op("*"),
                    b'/' => Tok::Op("/"),
                    b'^' => Tok::Op("^"),
                    b'<' => Tok::Op("<"),
                    b'>' => Tok::Op(">"),
                    b'(' => Tok::LParen,
                    b')' => Tok::RParen,
                    b',' => Tok::Comma,
                    _ => {
                        let ch = text[start..].chars().next().unwrap_or('?');
                        return Err(SyntaxError {
                            message: format!("unexpected character {ch:?}"),
                            span: Span {
                                start,
                                end: start + ch.len_utf8(),
                            },
                        });
                    }
                }
            }
        };
        out.push((tok, Span { start, end: i }));
    }
    out.push((
        Tok::End,
        Span {
            start: text.len(),
            end: text.len(),
        },
    ));
    Ok(out)
}

struct Parser {
    toks: Vec<(Tok, Span)>,
    pos: usize,
    depth: usize,
}

/// Parses one expression.
pub fn parse(text: &str) -> Result<Ast, SyntaxError> {
    if text.len() > MAX_EXPR_LEN {
        return Err(SyntaxError {
            message: format!("expression is {} bytes long, at most {MAX_EXPR_LEN}", text.len()),
            span: Span { start: 0, end: 0 },
        });
    }
    let mut p = Parser {
        toks: lex(text)?,
        pos: 0,
        depth: 0,
    };
    if p.peek() == &Tok::End {
        return Err(SyntaxError {
            message: "empty expression".into(),
            span: Span { start: 0, end: 0 },
        });
    }
    let e = p.cmp()?;
    match p.peek() {
        Tok::End => Ok(e),
        _ => Err(p.unexpected("an operator or the end")),
    }
}

impl Parser {
    fn peek(&self) -> &Tok {
        &self.toks[self.pos].0
    }
    fn span(&self) -> Span {
        self.toks[self.pos].1
    }
    fn bump(&mut self) -> (Tok, Span) {
        let t = self.toks[self.pos].clone();
        if self.pos + 1 < self.toks.len() {
            self.pos += 1;
        }
        t
    }
    fn unexpected(&self, wanted: &str) -> SyntaxError {
        let what = match self.peek() {
            Tok::End => "the end of the expression".to_string(),
            Tok::Num(v) => format!("number {v}"),
            Tok::Name(n) => format!("name {n:?}"),
            Tok::Op(o) => format!("{o:?}"),
            Tok::LParen => "\"(\"".into(),
            Tok::RParen => "\")\"".into(),
            Tok::Comma => "\",\"".into(),
        };
        SyntaxError {
            message: format!("expected {wanted}, found {what}"),
            span: self.span(),
        }
    }
    fn enter(&mut self) -> Result<(), SyntaxError> {
        self.depth += 1;
        if self.depth > MAX_DEPTH {
            return Err(SyntaxError {
                message: format!("nested more than {MAX_DEPTH} deep"),
                span: self.span(),
            });
        }
        Ok(())
    }

    fn cmp(&mut self) -> Result<Ast, SyntaxError> {
        let a = self.sum()?;
        let op = match self.peek() {
            Tok::Op("<") => BinOp::Lt,
            Tok::Op("<=") => BinOp::Le,
            Tok::Op(">") => BinOp::Gt,
            Tok::Op(">=") => BinOp::Ge,
            Tok::Op("==") => BinOp::Eq,
            Tok::Op("!=") => BinOp::Ne,
            _ => return Ok(a),
        };
        self.bump();
        let b = self.sum()?;
        if matches!(self.peek(), Tok::Op("<" | "<=" | ">" | ">=" | "==" | "!=")) {
            return Err(SyntaxError {
                message: "comparisons do not chain: write a < b and b < c as (a < b) * (b < c)".into(),
                span: self.span(),
            });
        }
        Ok(bin(op, a, b))
    }

    fn sum(&mut self) -> Result<Ast, SyntaxError> {
        let mut a = self.product()?;
        loop {
            let op = match self.peek() {
                Tok::Op("+") => BinOp::Add,
                Tok::Op("-") => BinOp::Sub,
                _ => return Ok(a),
            };
            self.bump();
            let b = self.product()?;
            a = bin(op, a, b);
        }
    }

    fn product(&mut self) -> Result<Ast, SyntaxError> {
        let mut a = self.unary()?;
        loop {
            let op = match self.peek() {
                Tok::Op("*") => BinOp::Mul,
                Tok::Op("/") => BinOp::Div,
                _ => return Ok(a),
            };
            self.bump();
            let b = self.unary()?;
            a = bin(op, a, b);
        }
    }

    fn unary(&mut self) -> Result<Ast, SyntaxError> {
        self.enter()?;
        let r = if self.peek() == &Tok::Op("-") {
            let (_, s) = self.bump();
            let a = self.unary()?;
            let span = Span {
                start: s.start,
                end: a.span.end,
            };
            Ok(Ast {
                kind: AstKind::Neg(Box::new(a)),
                span,
            })
        } else if self.peek() == &Tok::Op("+") {
            self.bump();
            self.unary()
        } else {
            self.power()
        };
        self.depth -= 1;
        r
    }

    fn power(&mut self) -> Result<Ast, SyntaxError> {
        let a = self.atom()?;
        if self.peek() == &Tok::Op("^") {
            self.bump();
            let b = self.unary()?;
            return Ok(bin(BinOp::Pow, a, b));
        }
        Ok(a)
    }

    fn atom(&mut self) -> Result<Ast, SyntaxError> {
        self.enter()?;
        let here = self.pos;
        let (tok, span) = self.bump();
        let r = match tok {
            Tok::Num(v) => Ok(Ast {
                kind: AstKind::Num(v),
                span,
            }),
            Tok::Name(name) => {
                if self.peek() == &Tok::LParen {
                    self.bump();
                    let mut args = vec![self.cmp()?];
                    while self.peek() == &Tok::Comma {
                        self.bump();
                        args.push(self.cmp()?);
                    }
                    if self.peek() != &Tok::RParen {
                        return Err(self.unexpected("\",\" or \")\""));
                    }
                    let (_, close) = self.bump();
                    Ok(Ast {
                        kind: AstKind::Call(name, args),
                        span: Span {
                            start: span.start,
                            end: close.end,
                        },
                    })
                } else {
                    Ok(Ast {
                        kind: AstKind::Name(name),
                        span,
                    })
                }
            }
            Tok::LParen => {
                let e = self.cmp()?;
                if self.peek() != &Tok::RParen {
                    return Err(self.unexpected("\")\""));
                }
                self.bump();
                Ok(e)
            }
            _ => {
                self.pos = here;
                Err(self.unexpected("a number, a name or \"(\""))
            }
        };
        self.depth -= 1;
        r
    }
}

fn bin(op: BinOp, a: Ast, b: Ast) -> Ast {
    let span = Span {
        start: a.span.start,
        end: b.span.end,
    };
    Ast {
        kind: AstKind::Bin(op, Box::new(a), Box::new(b)),
        span,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn show(a: &Ast) -> String {
        match &a.kind {
            AstKind::Num(v) => format!("{v}"),
            AstKind::Name(n) => n.clone(),
            AstKind::Neg(x) => format!("(-{})", show(x)),
            AstKind::Bin(op, x, y) => format!("({} {op:?} {})", show(x), show(y)),
            AstKind::Call(f, args) => format!("{f}({})", args.iter().map(show).collect::<Vec<_>>().join(", ")),
        }
    }

    #[test]
    fn precedence_and_associativity() {
        let cases = [
            ("1 + 2 * 3", "(1 Add (2 Mul 3))"),
            ("1 - 2 - 3", "((1 Sub 2) Sub 3)"),
            ("a / b / c", "((a Div b) Div c)"),
            ("-x^2", "(-(x Pow 2))"),
            ("2^-1", "(2 Pow (-1))"),
            ("a^b^c", "(a Pow (b Pow c))"),
            ("x ** 2", "(x Pow 2)"),
            ("a + b < c * d", "((a Add b) Lt (c Mul d))"),
            ("atan2(y, x - 1)", "atan2(y, (x Sub 1))"),
            ("1.5e-3 * .5", "(0.0015 Mul 0.5)"),
            ("+x", "x"),
        ];
        for (text, want) in cases {
            assert_eq!(show(&parse(text).unwrap()), want, "{text}");
        }
    }

    #[test]
    fn errors_say_what_and_where() {
        let cases = [
            ("1 +", 4, "expected a number"),
            ("(a + b", 7, "expected \")\""),
            ("a b", 3, "expected an operator"),
            ("a $ b", 3, "unexpected character '$'"),
            ("f(a,", 5, "expected a number"),
            ("", 1, "empty"),
            ("a < b < c", 7, "do not chain"),
            ("1e999", 1, "overflows"),
        ];
        for (text, col, msg) in cases {
            let e = parse(text).unwrap_err();
            assert_eq!(e.span.start + 1, col, "{text}: {e}");
            assert!(e.message.contains(msg), "{text}: {e}");
        }
    }

    #[test]
    fn depth_and_length_are_bounded() {
        let deep = format!("{}x{}", "(".repeat(100), ")".repeat(100));
        assert!(parse(&deep).unwrap_err().message.contains("nested"));
        let negs = format!("{}x", "-".repeat(1000));
        assert!(parse(&negs).unwrap_err().message.contains("nested"));
        let long = "x+".repeat(MAX_EXPR_LEN) + "x";
        assert!(parse(&long).unwrap_err().message.contains("bytes long"));
    }
}

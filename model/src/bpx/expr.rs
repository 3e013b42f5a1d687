//! BPX expression strings: a parser and evaluator with Python's semantics and hard limits.
//!
//! The grammar is the subset of Python that BPX allows (the `bpx` package's pyparsing
//! grammar, evaluated by Python with `exp`, `tanh` and `cosh` in scope):
//!
//! ```text
//! expr  := term (("+" | "-") term)*
//! term  := unary (("*" | "/") unary)*
//! unary := ("+" | "-") unary | power
//! power := atom ("**" unary)?          right-associative; binds tighter than a sign on its left
//! atom  := number | "x" | ("exp" | "tanh" | "cosh") "(" expr ")" | "(" expr ")"
//! ```
//!
//! So `-x**2` is `-(x**2)`, `2**3**2` is `2**9` and `2**-1` is `0.5`, as in Python; `/` is
//! true division. Numbers are Python's decimal literals (`1`, `1.5`, `.5`, `5.`, `1e-5`,
//! `1E+3`); an integer with a leading zero (`012`) is refused, as Python refuses it.
//!
//! An expression arrives over the network, so everything about it is bounded: its length
//! ([`MAX_EXPRESSION_BYTES`]), its nesting ([`MAX_EXPRESSION_DEPTH`], counted by the
//! recursive-descent parser itself, so `((((...` or `----...x` of any length never
//! deepens the stack past the limit), and its size ([`MAX_EXPRESSION_OPERATIONS`]). It
//! compiles to postfix code that is evaluated with an explicit stack: no recursion at
//! evaluation time, whatever the shape of the tree.
//!
//! Evaluation is IEEE arithmetic, as PyBaMM's (numpy's, casadi's) is: where Python's
//! `math` would raise (division by zero, overflow, a negative number to a fractional
//! power), the result here is an infinity or a NaN, which the caller refuses.

/// The longest expression accepted, bytes.
pub const MAX_EXPRESSION_BYTES: usize = 64 * 1024;
/// The deepest nesting accepted: parentheses, function calls, signs and exponents each
/// open one level.
pub const MAX_EXPRESSION_DEPTH: usize = 64;
/// The most operations (numbers, `x`, operators, calls) an expression may compile to.
pub const MAX_EXPRESSION_OPERATIONS: usize = 10_000;

/// One step of the postfix code.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Op {
    Number(f64),
    X,
    Neg,
    Add,
    Sub,
    Mul,
    Div,
    Pow,
    Exp,
    Tanh,
    Cosh,
}

/// A parsed BPX expression in `x`.
#[derive(Debug, Clone, PartialEq)]
pub struct Expression {
    source: String,
    code: Vec<Op>,
    max_stack: usize,
}

impl Expression {
    /// Parses `source`; the error says what is wrong and where (a 1-based column).
    pub fn parse(source: &str) -> Result<Self, String> {
        if source.len() > MAX_EXPRESSION_BYTES {
            return Err(format!(
                "expression is {} bytes long; at most {MAX_EXPRESSION_BYTES} are accepted",
                source.len()
            ));
        }
        let mut p = Parser {
            src: source,
            pos: 0,
            depth: 0,
            code: Vec::new(),
            height: 0,
            max_height: 0,
        };
        p.skip_space()?;
        if p.pos == source.len() {
            return Err("empty expression".into());
        }
        p.expr()?;
        if let Some(tok) = p.peek()? {
            return Err(p.error_at(tok.start, &format!("unexpected {}", tok.kind.describe())));
        }
        Ok(Self {
            source: source.to_string(),
            code: p.code,
            max_stack: p.max_height,
        })
    }

    /// The text the expression was parsed from.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// How many operations the expression compiled to (the cost of one evaluation).
    pub fn operations(&self) -> usize {
        self.code.len()
    }

    /// The value at `x`.
    pub fn eval(&self, x: f64) -> f64 {
        let mut stack = Vec::with_capacity(self.max_stack);
        self.eval_with(x, &mut stack)
    }

    /// The value at `x`, using `stack` as working memory.
    pub fn eval_with(&self, x: f64, stack: &mut Vec<f64>) -> f64 {
        stack.clear();
        for op in &self.code {
            let unary = |stack: &mut Vec<f64>, f: fn(f64) -> f64| {
                if let Some(a) = stack.last_mut() {
                    *a = f(*a);
                }
            };
            let binary = |stack: &mut Vec<f64>, f: fn(f64, f64) -> f64| {
                let b = stack.pop().unwrap_or(f64::NAN);
                if let Some(a) = stack.last_mut() {
                    *a = f(*a, b);
                }
            };
            match *op {
                Op::Number(v) => stack.push(v),
                Op::X => stack.push(x),
                Op::Neg => unary(stack, |a| -a),
                Op::Exp => unary(stack, f64::exp),
                Op::Tanh => unary(stack, f64::tanh),
                Op::Cosh => unary(stack, f64::cosh),
                Op::Add => binary(stack, |a, b| a + b),
                Op::Sub => binary(stack, |a, b| a - b),
                Op::Mul => binary(stack, |a, b| a * b),
                Op::Div => binary(stack, |a, b| a / b),
                Op::Pow => binary(stack, f64::powf),
            }
        }
        // The parser emits well-formed code: exactly one value is left.
        match stack.as_slice() {
            [v] => *v,
            _ => f64::NAN,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind<'a> {
    Number(f64),
    Name(&'a str),
    Plus,
    Minus,
    Star,
    Power,
    Slash,
    Open,
    Close,
    Comma,
}

impl Kind<'_> {
    fn describe(&self) -> String {
        match self {
            Kind::Number(_) => "number".into(),
            Kind::Name(n) => format!("`{}`", crate::quote::quote(n)),
            Kind::Plus => "`+`".into(),
            Kind::Minus => "`-`".into(),
            Kind::Star => "`*`".into(),
            Kind::Power => "`**`".into(),
            Kind::Slash => "`/`".into(),
            Kind::Open => "`(`".into(),
            Kind::Close => "`)`".into(),
            Kind::Comma => "`,`".into(),
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Token<'a> {
    kind: Kind<'a>,
    start: usize,
    end: usize,
}

struct Parser<'a> {
    src: &'a str,
    /// Byte offset of the next unread character.
    pos: usize,
    depth: usize,
    code: Vec<Op>,
    height: usize,
    max_height: usize,
}

impl<'a> Parser<'a> {
    fn error_at(&self, byte: usize, message: &str) -> String {
        let column = self.src[..byte.min(self.src.len())].chars().count() + 1;
        format!("column {column}: {message}")
    }

    fn skip_space(&mut self) -> Result<(), String> {
        let bytes = self.src.as_bytes();
        while let Some(&b) = bytes.get(self.pos) {
            match b {
                b' ' | b'\t' => self.pos += 1,
                b'\n' | b'\r' => {
                    return Err(
                        self.error_at(self.pos, "line break: an expression is one line of Python")
                    )
                }
                _ => break,
            }
        }
        Ok(())
    }

    /// The next token without consuming it (`None` at the end).
    fn peek(&mut self) -> Result<Option<Token<'a>>, String> {
        self.skip_space()?;
        let bytes = self.src.as_bytes();
        let start = self.pos;
        let Some(&b) = bytes.get(start) else {
            return Ok(None);
        };
        let one = |kind| {
            Ok(Some(Token {
                kind,
                start,
                end: start + 1,
            }))
        };
        match b {
            b'+' => one(Kind::Plus),
            b'-' => one(Kind::Minus),
            b'/' => one(Kind::Slash),
            b'(' => one(Kind::Open),
            b')' => one(Kind::Close),
            b',' => one(Kind::Comma),
            b'*' if bytes.get(start + 1) == Some(&b'*') => Ok(Some(Token {
                kind: Kind::Power,
                start,
                end: start + 2,
            })),
            b'*' => one(Kind::Star),
            b'0'..=b'9' | b'.' => self.number(start).map(Some),
            b'a'..=b'z' | b'A'..=b'Z' | b'_' => {
                let end = start
                    + bytes[start..]
                        .iter()
                        .take_while(|c| c.is_ascii_alphanumeric() || **c == b'_')
                        .count();
                Ok(Some(Token {
                    kind: Kind::Name(&self.src[start..end]),
                    start,
                    end,
                }))
            }
            _ => {
                let c = self.src[start..].chars().next().unwrap_or('?');
                Err(self.error_at(
                    start,
                    &format!("unexpected character `{}`", c.escape_debug()),
                ))
            }
        }
    }

    /// A Python decimal literal starting at `start`.
    fn number(&self, start: usize) -> Result<Token<'a>, String> {
        let bytes = self.src.as_bytes();
        let digits = |from: usize| {
            bytes[from..]
                .iter()
                .take_while(|c| c.is_ascii_digit())
                .count()
        };
        let int_len = digits(start);
        let mut end = start + int_len;
        let mut frac_len = 0;
        let mut is_float = false;
        if bytes.get(end) == Some(&b'.') {
            is_float = true;
            frac_len = digits(end + 1);
            end += 1 + frac_len;
        }
        if int_len + frac_len == 0 {
            return Err(self.error_at(start, "`.` without digits"));
        }
        if matches!(bytes.get(end), Some(b'e' | b'E')) {
            let mut k = end + 1;
            if matches!(bytes.get(k), Some(b'+' | b'-')) {
                k += 1;
            }
            let exp_len = digits(k);
            if exp_len == 0 {
                return Err(self.error_at(start, "number with an exponent but no exponent digits"));
            }
            is_float = true;
            end = k + exp_len;
        }
        if matches!(bytes.get(end), Some(c) if c.is_ascii_alphanumeric() || *c == b'_' || *c == b'.')
        {
            return Err(self.error_at(start, "invalid number"));
        }
        let text = &self.src[start..end];
        if !is_float && text.len() > 1 && text.starts_with('0') && text.bytes().any(|c| c != b'0') {
            return Err(self.error_at(
                start,
                "leading zeros in an integer are not allowed (Python refuses them)",
            ));
        }
        let value: f64 = text
            .parse()
            .map_err(|_| self.error_at(start, "invalid number"))?;
        Ok(Token {
            kind: Kind::Number(value),
            start,
            end,
        })
    }

    fn next(&mut self) -> Result<Option<Token<'a>>, String> {
        let t = self.peek()?;
        if let Some(t) = t {
            self.pos = t.end;
        }
        Ok(t)
    }

    fn enter(&mut self, at: usize) -> Result<(), String> {
        self.depth += 1;
        if self.depth > MAX_EXPRESSION_DEPTH {
            return Err(self.error_at(
                at,
                &format!(
                    "nested more than {MAX_EXPRESSION_DEPTH} levels deep \
                     (parentheses, calls, signs and powers each open one)"
                ),
            ));
        }
        Ok(())
    }

    fn leave(&mut self) {
        self.depth -= 1;
    }

    fn emit(&mut self, op: Op) -> Result<(), String> {
        if self.code.len() >= MAX_EXPRESSION_OPERATIONS {
            return Err(self.error_at(
                self.pos,
                &format!("more than {MAX_EXPRESSION_OPERATIONS} operations"),
            ));
        }
        match op {
            Op::Number(_) | Op::X => {
                self.height += 1;
                self.max_height = self.max_height.max(self.height);
            }
            Op::Add | Op::Sub | Op::Mul | Op::Div | Op::Pow => {
                self.height = self.height.saturating_sub(1)
            }
            Op::Neg | Op::Exp | Op::Tanh | Op::Cosh => {}
        }
        self.code.push(op);
        Ok(())
    }

    fn expr(&mut self) -> Result<(), String> {
        self.term()?;
        loop {
            let op = match self.peek()?.map(|t| t.kind) {
                Some(Kind::Plus) => Op::Add,
                Some(Kind::Minus) => Op::Sub,
                _ => return Ok(()),
            };
            self.next()?;
            self.term()?;
            self.emit(op)?;
        }
    }

    fn term(&mut self) -> Result<(), String> {
        self.unary()?;
        loop {
            let op = match self.peek()?.map(|t| t.kind) {
                Some(Kind::Star) => Op::Mul,
                Some(Kind::Slash) => Op::Div,
                _ => return Ok(()),
            };
            self.next()?;
            self.unary()?;
            self.emit(op)?;
        }
    }

    fn unary(&mut self) -> Result<(), String> {
        match self.peek()? {
            Some(
                t @ Token {
                    kind: Kind::Plus | Kind::Minus,
                    ..
                },
            ) => {
                self.next()?;
                self.enter(t.start)?;
                self.unary()?;
                self.leave();
                if t.kind == Kind::Minus {
                    self.emit(Op::Neg)?;
                }
                Ok(())
            }
            _ => self.power(),
        }
    }

    fn power(&mut self) -> Result<(), String> {
        self.atom()?;
        if let Some(
            t @ Token {
                kind: Kind::Power, ..
            },
        ) = self.peek()?
        {
            self.next()?;
            self.enter(t.start)?;
            self.unary()?;
            self.leave();
            self.emit(Op::Pow)?;
        }
        Ok(())
    }

    fn atom(&mut self) -> Result<(), String> {
        let at = self.pos;
        let Some(t) = self.next()? else {
            return Err(self.error_at(at, "expression ends where a value was expected"));
        };
        match t.kind {
            Kind::Number(v) => self.emit(Op::Number(v)),
            Kind::Open => {
                self.enter(t.start)?;
                self.expr()?;
                self.close(t.start)?;
                self.leave();
                Ok(())
            }
            Kind::Name(name) => {
                let called = matches!(
                    self.peek()?,
                    Some(Token {
                        kind: Kind::Open,
                        ..
                    })
                );
                match (name, called) {
                    ("x", false) => self.emit(Op::X),
                    ("x", true) => Err(self.error_at(t.start, "`x` is not a function")),
                    (_, false) => Err(self.error_at(
                        t.start,
                        &format!(
                            "unknown variable `{}`: a BPX expression has one variable, `x`",
                            crate::quote::quote(name)
                        ),
                    )),
                    (_, true) => {
                        let op = match name {
                            "exp" => Op::Exp,
                            "tanh" => Op::Tanh,
                            "cosh" => Op::Cosh,
                            other => {
                                return Err(self.error_at(
                                    t.start,
                                    &format!(
                                        "unknown function `{}`: BPX expressions may call only \
                                         exp, tanh and cosh",
                                        crate::quote::quote(other)
                                    ),
                                ))
                            }
                        };
                        let open = self.next()?.map_or(t.end, |o| o.start);
                        self.enter(open)?;
                        self.expr()?;
                        if let Some(
                            c @ Token {
                                kind: Kind::Comma, ..
                            },
                        ) = self.peek()?
                        {
                            return Err(
                                self.error_at(c.start, &format!("`{name}` takes one argument"))
                            );
                        }
                        self.close(open)?;
                        self.leave();
                        self.emit(op)
                    }
                }
            }
            other => Err(self.error_at(
                t.start,
                &format!("expected a value, found {}", other.describe()),
            )),
        }
    }

    fn close(&mut self, open: usize) -> Result<(), String> {
        match self.next()? {
            Some(Token {
                kind: Kind::Close, ..
            }) => Ok(()),
            Some(t) => Err(self.error_at(
                t.start,
                &format!("expected `)`, found {}", t.kind.describe()),
            )),
            None => Err(self.error_at(open, "`(` is never closed")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(s: &str, x: f64) -> f64 {
        Expression::parse(s).unwrap().eval(x)
    }

    #[test]
    fn python_precedence() {
        assert_eq!(at("-x**2", 3.0), -9.0);
        assert_eq!(at("2**3**2", 0.0), 512.0);
        assert_eq!(at("-2**-2", 0.0), -0.25);
        assert_eq!(at("1 - 2 - 3", 0.0), -4.0);
        assert_eq!(at("8 / 4 / 2", 0.0), 1.0);
        assert_eq!(at("2 * -x", 3.0), -6.0);
    }

    #[test]
    fn errors_say_where() {
        let e = Expression::parse("1 + sqrt(x)").unwrap_err();
        assert!(e.contains("column 5") && e.contains("sqrt"), "{e}");
        let e = Expression::parse("(x").unwrap_err();
        assert!(e.contains("never closed"), "{e}");
    }
}

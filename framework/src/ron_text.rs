//! RON text as its author wrote it, for messages about it: the tokens with their lines and
//! columns (comments and whitespace left out), so an error can point at the token at fault and
//! name the bracket still open.

/// What a token is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Kind {
    /// `(`, `[` or `{`.
    Open(char),
    /// `)`, `]` or `}`.
    Close(char),
    /// An identifier, a number or any other run of characters up to a delimiter.
    Word,
    /// A string literal, quotes included.
    Str,
    /// `:` or `,`.
    Punct(char),
}

/// One token of the text.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Token<'a> {
    pub kind: Kind,
    pub text: &'a str,
    /// Byte offset of its first character.
    pub start: usize,
    /// 1-based line.
    pub line: usize,
    /// 1-based column, in characters.
    pub column: usize,
}

/// The tokens of `text` and the byte ranges of its comments.
pub(crate) struct Lexed<'a> {
    pub tokens: Vec<Token<'a>>,
    comments: Vec<(usize, usize)>,
    text: &'a str,
}

pub(crate) fn lex(text: &str) -> Lexed<'_> {
    let bytes = text.as_bytes();
    let (mut tokens, mut comments) = (Vec::new(), Vec::new());
    let (mut k, mut line, mut line_start) = (0usize, 1usize, 0usize);
    let column = |at: usize, line_start: usize| text[line_start..at].chars().count() + 1;
    while k < bytes.len() {
        let c = bytes[k];
        let start = k;
        match c {
            b'\n' => {
                line += 1;
                line_start = k + 1;
                k += 1;
            }
            c if c.is_ascii_whitespace() => k += 1,
            b'/' if bytes.get(k + 1) == Some(&b'/') => {
                while k < bytes.len() && bytes[k] != b'\n' {
                    k += 1;
                }
                comments.push((start, k));
            }
            b'/' if bytes.get(k + 1) == Some(&b'*') => {
                k += 2;
                while k < bytes.len() && !(bytes[k] == b'*' && bytes.get(k + 1) == Some(&b'/')) {
                    if bytes[k] == b'\n' {
                        line += 1;
                        line_start = k + 1;
                    }
                    k += 1;
                }
                k = (k + 2).min(bytes.len());
                comments.push((start, k));
            }
            b'"' => {
                let (token_line, token_column) = (line, column(start, line_start));
                k += 1;
                while k < bytes.len() && bytes[k] != b'"' {
                    if bytes[k] == b'\\' {
                        k += 1;
                    } else if bytes[k] == b'\n' {
                        line += 1;
                        line_start = k + 1;
                    }
                    k += 1;
                }
                k = (k + 1).min(bytes.len());
                let text = &text[start..k];
                tokens.push(Token { kind: Kind::Str, text, start, line: token_line, column: token_column });
            }
            _ => {
                let kind = match c {
                    b'(' | b'[' | b'{' => Some(Kind::Open(c as char)),
                    b')' | b']' | b'}' => Some(Kind::Close(c as char)),
                    b':' | b',' => Some(Kind::Punct(c as char)),
                    _ => None,
                };
                match kind {
                    Some(_) => k += 1,
                    None => {
                        while k < bytes.len()
                            && !bytes[k].is_ascii_whitespace()
                            && !b"()[]{}:,\"".contains(&bytes[k])
                        {
                            k += 1;
                        }
                    }
                }
                let kind = kind.unwrap_or(Kind::Word);
                let text = &text[start..k];
                tokens.push(Token { kind, text, start, line, column: column(start, line_start) });
            }
        }
    }
    Lexed { tokens, comments, text }
}

impl<'a> Lexed<'a> {
    /// The byte offset of 1-based `line`:`column` (the end of the text past its last line).
    pub fn offset(&self, line: usize, column: usize) -> usize {
        let mut at = 0;
        for (i, l) in self.text.split_inclusive('\n').enumerate() {
            if i + 1 == line {
                return at + l.char_indices().nth(column.saturating_sub(1)).map_or(l.len(), |(b, _)| b);
            }
            at += l.len();
        }
        self.text.len()
    }

    /// Where a parser's error at `offset` really is: when it stopped after a comment (or in the
    /// blank space after one), the next token; otherwise the offset itself.
    pub fn at_token(&self, offset: usize) -> Option<&Token<'a>> {
        let before = self.text[..offset].trim_end();
        let after_comment =
            self.comments.iter().any(|&(s, e)| s < offset && e >= before.len() && e <= offset)
                || self.comments.iter().any(|&(s, e)| s <= offset && offset < e);
        match after_comment {
            true => self.tokens.iter().find(|t| t.start >= offset),
            false => None,
        }
    }

    /// The brackets opened before `offset` and not closed there, innermost last.
    pub fn open_at(&self, offset: usize) -> Vec<usize> {
        let mut open = Vec::new();
        for (i, t) in self.tokens.iter().enumerate().take_while(|(_, t)| t.start < offset) {
            match t.kind {
                Kind::Open(_) => open.push(i),
                Kind::Close(_) => {
                    open.pop();
                }
                _ => {}
            }
        }
        open
    }

    /// The open bracket `index` as an author would find it: `` `(` of `Navigation(` at 7:28 ``.
    pub fn describe_open(&self, index: usize) -> String {
        let t = &self.tokens[index];
        let mut head = String::new();
        if let Some(word) = index.checked_sub(1).map(|i| &self.tokens[i]).filter(|w| w.kind == Kind::Word) {
            head = format!(" of `{}{}`", word.text, t.text);
        } else if let Some(key) = index
            .checked_sub(2)
            .map(|i| &self.tokens[i])
            .filter(|k| k.kind == Kind::Word && self.tokens[index - 1].kind == Kind::Punct(':'))
        {
            head = format!(" of `{}: {}`", key.text, t.text);
        }
        format!("the `{}`{head} at {}:{}", t.text, t.line, t.column)
    }

    /// The indentation of 1-based `line`, in characters.
    pub fn indent(&self, line: usize) -> usize {
        let text = self.text.lines().nth(line.saturating_sub(1)).unwrap_or_default();
        text.chars().take_while(|c| c.is_whitespace()).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_carry_their_lines_and_columns_and_leave_comments_out() {
        let text = "A( // note (not a bracket)\n  b: \"x)\", /* c\n d */ c: [1.5],\n)";
        let lexed = lex(text);
        let words: Vec<(&str, usize, usize)> =
            lexed.tokens.iter().map(|t| (t.text, t.line, t.column)).collect();
        assert_eq!(
            words,
            [
                ("A", 1, 1),
                ("(", 1, 2),
                ("b", 2, 3),
                (":", 2, 4),
                ("\"x)\"", 2, 6),
                (",", 2, 10),
                ("c", 3, 7),
                (":", 3, 8),
                ("[", 3, 10),
                ("1.5", 3, 11),
                ("]", 3, 14),
                (",", 3, 15),
                (")", 4, 1)
            ]
        );
        assert_eq!(lexed.offset(3, 7), text.find("c:").expect("c"));
    }

    #[test]
    fn an_error_after_a_comment_moves_to_the_next_token_and_names_the_open_bracket() {
        let text = "S(\n    env: Nav((\n        map: 1,\n    ),\n    // the agent\n    agent: 2,\n)";
        let lexed = lex(text);
        // The parser stops at the end of the comment line.
        let end_of_comment = text.find("agent\n").expect("comment") + "agent".len();
        let token = lexed.at_token(end_of_comment).expect("a token after the comment");
        assert_eq!((token.text, token.line, token.column), ("agent", 6, 5));
        let open = lexed.open_at(token.start);
        assert_eq!(lexed.describe_open(*open.last().expect("open")), "the `(` of `Nav(` at 2:13");
        // Not after a comment: the position stands.
        assert!(lexed.at_token(text.find("map").expect("map")).is_none());
    }
}

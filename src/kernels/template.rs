//! The one templating helper for WGSL: `{{ name }}` holes in a `.wgsl` file are filled with
//! values given by the kernel's Rust side. It fails loudly on a hole left unfilled and on a
//! value given for no hole, so a shader and its Rust side cannot drift apart silently.
//!
//! It also unrolls loops, because lavapipe (Mesa 22.3) does not: a loop over a private array
//! stays a loop with dynamic indices, which spill to memory and ran the conv 5x slower. Lines
//! between `//@unroll NAME < BOUND` and `//@end` are repeated for NAME = 0..BOUND, with every
//! whole-word NAME replaced by the literal `iu` and `@NAME` by the bare number `i` (so that
//! `acc@p` names one scalar per iteration); BOUND is a number or the name of a filled value.
//! Unrolls nest.
//!
//! Lines between `//@if NAME` and `//@end` (or an `//@else`) are kept where the filled value
//! NAME is 1 and dropped where it is 0, the `//@else` part the other way round: for code that
//! must not appear at all in a variant, such as subgroup built-ins on a device without them.

use crate::{Error, Result};

/// Shared WGSL, pasted into a shader through a hole of the same name.
pub const PHILOX_WGSL: &str = include_str!("../../shaders/common/philox.wgsl");

/// Fills every `{{ name }}` hole of `template` (the shader file named `shader`).
pub fn fill(shader: &str, template: &str, values: &[(&str, String)]) -> Result<String> {
    let err = |reason: String| Error::internal(format!("shader template `{shader}`"), reason);
    let mut out = String::with_capacity(template.len() + 1024);
    let mut used = vec![false; values.len()];
    let mut rest = template;
    while let Some(start) = rest.find("{{") {
        out.push_str(&rest[..start]);
        let after = &rest[start + 2..];
        let end = after
            .find("}}")
            .ok_or_else(|| err("a `{{` has no closing `}}`".into()))?;
        let name = after[..end].trim();
        let idx = values
            .iter()
            .position(|(n, _)| *n == name)
            .ok_or_else(|| err(format!("hole `{name}` was not filled")))?;
        used[idx] = true;
        out.push_str(&values[idx].1);
        rest = &after[end + 2..];
    }
    out.push_str(rest);
    let lines: Vec<&str> = out.lines().collect();
    let kept = select(&lines, values, &mut used).map_err(err)?;
    let lines: Vec<&str> = kept.iter().map(String::as_str).collect();
    let mut unrolled = Vec::with_capacity(lines.len());
    unroll(&lines, values, &mut used, &mut unrolled).map_err(err)?;
    if let Some(i) = used.iter().position(|u| !u) {
        return Err(err(format!("value `{}` has no hole", values[i].0)));
    }
    Ok(unrolled.join("\n") + "\n")
}

const UNROLL: &str = "//@unroll ";
const END: &str = "//@end";
const IF: &str = "//@if ";
const ELSE: &str = "//@else";

/// Keeps the lines of `lines` that their `//@if` blocks select (the `//@unroll` blocks are
/// passed on whole, their `//@end` included).
fn select(
    lines: &[&str],
    values: &[(&str, String)],
    used: &mut [bool],
) -> Result<Vec<String>, String> {
    // One entry per open block: Some(keeping) for an `//@if`, None for an `//@unroll`.
    let mut open: Vec<Option<bool>> = Vec::new();
    let mut out = Vec::with_capacity(lines.len());
    for (i, raw) in lines.iter().enumerate() {
        let line = raw.trim();
        let keeping = open.iter().all(|b| b.unwrap_or(true));
        if let Some(name) = line.strip_prefix(IF) {
            let name = name.trim();
            let idx = values
                .iter()
                .position(|(n, _)| *n == name)
                .ok_or_else(|| format!("line {}: `//@if {name}` names no filled value", i + 1))?;
            used[idx] = true;
            let on = match values[idx].1.trim_end_matches('u') {
                "1" => true,
                "0" => false,
                other => {
                    return Err(format!(
                        "line {}: `//@if {name}` needs 0 or 1, not `{other}`",
                        i + 1
                    ))
                }
            };
            open.push(Some(on));
        } else if line.starts_with(ELSE) {
            match open.last_mut() {
                Some(Some(on)) => *on = !*on,
                _ => return Err(format!("line {}: `//@else` outside an `//@if`", i + 1)),
            }
        } else if line.starts_with(END) {
            match open.pop() {
                Some(Some(_)) => {}
                Some(None) if keeping => out.push(raw.to_string()),
                Some(None) => {}
                None => return Err(format!("line {}: `//@end` without a block", i + 1)),
            }
        } else {
            if line.starts_with(UNROLL) {
                open.push(None);
            }
            if keeping {
                out.push(raw.to_string());
            }
        }
    }
    if let Some(Some(_)) = open.last() {
        return Err("an `//@if` has no `//@end`".into());
    }
    Ok(out)
}

/// Expands the `//@unroll` blocks of `lines` into `out`.
fn unroll(
    lines: &[&str],
    values: &[(&str, String)],
    used: &mut [bool],
    out: &mut Vec<String>,
) -> Result<(), String> {
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i].trim();
        if line.starts_with(END) {
            return Err(format!("line {}: `//@end` without `//@unroll`", i + 1));
        }
        let Some(header) = line.strip_prefix(UNROLL) else {
            out.push(lines[i].to_string());
            i += 1;
            continue;
        };
        let (name, bound) = header
            .split_once('<')
            .map(|(n, b)| (n.trim(), b.trim()))
            .ok_or_else(|| format!("line {}: expected `//@unroll NAME < BOUND`", i + 1))?;
        let bound_text = match values.iter().position(|(n, _)| *n == bound) {
            Some(idx) => {
                used[idx] = true;
                values[idx].1.as_str()
            }
            None => bound,
        };
        let count: u32 = bound_text
            .trim_end_matches('u')
            .parse()
            .map_err(|_| format!("line {}: unroll bound `{bound}` is not a number", i + 1))?;
        // Find the matching end.
        let mut depth = 0;
        let mut end = None;
        for (j, l) in lines.iter().enumerate().skip(i + 1) {
            let l = l.trim();
            if l.starts_with(UNROLL) {
                depth += 1;
            } else if l.starts_with(END) {
                if depth == 0 {
                    end = Some(j);
                    break;
                }
                depth -= 1;
            }
        }
        let end = end.ok_or_else(|| format!("line {}: `//@unroll` without `//@end`", i + 1))?;
        for k in 0..count {
            let body: Vec<String> = lines[i + 1..end]
                .iter()
                .map(|l| replace_word(l, name, &format!("{k}u")))
                .collect();
            let body_refs: Vec<&str> = body.iter().map(String::as_str).collect();
            unroll(&body_refs, values, used, out)?;
        }
        i = end + 1;
    }
    Ok(())
}

/// Replaces `@word` by the bare number (so `acc@p` names a scalar `acc3`) and every other
/// whole-word occurrence of `word` by `with` (the literal `3u`). `@word` may be followed by
/// a digit, an outer loop's number already in the name (`acc@h@r` inside `r`, then `h`).
fn replace_word(line: &str, word: &str, with: &str) -> String {
    let bare = with.trim_end_matches('u');
    let line = replace_whole(line, &format!("@{word}"), bare, false);
    replace_whole(&line, word, with, true)
}

/// Replaces occurrences of `word` that end a word, or with `start` that are a whole word;
/// without `start` a digit may follow (unroll names have none).
fn replace_whole(line: &str, word: &str, with: &str, start: bool) -> String {
    let is_ident = |c: char| c.is_ascii_alphanumeric() || c == '_';
    let ends = |c: char| if start { is_ident(c) } else { c.is_ascii_alphabetic() || c == '_' };
    let mut out = String::with_capacity(line.len());
    let mut rest = line;
    while let Some(pos) = rest.find(word) {
        // The character before, from the line so far (not only `rest`: `acc` is one word).
        out.push_str(&rest[..pos]);
        let before_ok = !start || !out.chars().next_back().is_some_and(is_ident);
        let after = &rest[pos + word.len()..];
        let after_ok = !after.chars().next().is_some_and(ends);
        out.push_str(if before_ok && after_ok { with } else { word });
        rest = after;
    }
    out.push_str(rest);
    out
}

/// Formats a u32 as a WGSL literal.
pub fn u(v: u32) -> String {
    format!("{v}u")
}

/// The value of a flag that `//@if` selects on, or that a shader reads as a constant: 1 or 0.
pub fn flag(on: bool) -> String {
    u(u32::from(on))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fills_holes_and_refuses_leftovers() {
        let t = "const K: u32 = {{ k }};\nconst S: u32 = {{s}};";
        let got = fill("t", t, &[("k", u(3)), ("s", u(1))]).unwrap();
        assert_eq!(got, "const K: u32 = 3u;\nconst S: u32 = 1u;\n");
        let missing = fill("t", t, &[("k", u(3))]).unwrap_err().to_string();
        assert!(missing.contains("hole `s` was not filled"), "{missing}");
        let extra = fill("t", t, &[("k", u(3)), ("s", u(1)), ("x", u(0))])
            .unwrap_err()
            .to_string();
        assert!(extra.contains("value `x` has no hole"), "{extra}");
        assert!(fill("t", "{{ k", &[]).is_err());
    }

    #[test]
    fn unrolls_nested_loops_by_whole_words() {
        let t = "//@unroll i < n\n//@unroll j < 2\nx[i][j] = xi + i;\n//@end\n//@end\ntail";
        let got = fill("t", t, &[("n", u(2))]).unwrap();
        assert_eq!(
            got,
            "x[0u][0u] = xi + 0u;\nx[0u][1u] = xi + 0u;\nx[1u][0u] = xi + 1u;\nx[1u][1u] = xi + 1u;\ntail\n"
        );
        let named = fill("t", "//@unroll p < 3\nvar acc@p = p;\n//@end", &[]).unwrap();
        assert_eq!(named, "var acc0 = 0u;\nvar acc1 = 1u;\nvar acc2 = 2u;\n");
        // A name's numbers in its own order, whichever loop is outer; `@c` is not `@cs`.
        let inner = "//@unroll r < 2\n//@unroll h < 2\n//@unroll c < 1\nacc@h@r@c = b@cs;\n//@end\n//@end\n//@end";
        assert_eq!(
            fill("t", inner, &[]).unwrap(),
            "acc000 = b@cs;\nacc100 = b@cs;\nacc010 = b@cs;\nacc110 = b@cs;\n"
        );
        assert!(fill("t", "//@unroll i < 2\nx", &[]).is_err());
        assert!(fill("t", "//@end", &[]).is_err());
        assert!(fill("t", "//@unroll i < m\n//@end", &[]).is_err());
    }

    #[test]
    fn keeps_the_selected_side_of_each_if() {
        let t = "a\n//@if on\nb\n//@else\nc\n//@end\n//@if off\nd\n//@end\n//@unroll i < 2\n//@if on\nx@i\n//@end\n//@end";
        let got = fill("t", t, &[("on", u(1)), ("off", u(0))]).unwrap();
        assert_eq!(got, "a\nb\nx0\nx1\n");
        let nested =
            "//@if off\n//@if on\nb\n//@end\n//@unroll i < 2\ny\n//@end\n//@else\nc\n//@end";
        assert_eq!(
            fill("t", nested, &[("on", u(1)), ("off", u(0))]).unwrap(),
            "c\n"
        );
        assert!(fill("t", "//@if on\nb", &[("on", u(1))]).is_err());
        assert!(fill("t", "//@else\n//@end", &[]).is_err());
        assert!(fill("t", "//@if k\n//@end", &[("k", u(3))]).is_err());
        assert!(fill("t", "//@if missing\n//@end", &[]).is_err());
    }
}

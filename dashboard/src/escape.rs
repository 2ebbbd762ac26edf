//! Escaping of every string that reaches a page, an SVG or a metric label
//! from outside (sweep names, failure messages, host names, table text).

/// Text safe inside HTML or SVG text and double- or single-quoted
/// attributes: `& < > " '` become entities, and control characters (which
/// a sweep name may hold) are shown as their `\u{..}` escape instead of
/// being sent to the browser.
pub fn html(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c if c.is_control() => out.push_str(&format!("\\u{{{:x}}}", c as u32)),
            c => out.push(c),
        }
    }
    out
}

/// A Prometheus label value (text exposition format): backslash, double
/// quote and line feed escaped; other control characters dropped.
pub fn label(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '\\' => out.push_str("\\\\"),
            '"' => out.push_str("\\\""),
            '\n' => out.push_str("\\n"),
            c if c.is_control() => {}
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markup_and_control_characters_never_pass_through() {
        let name = "<script>alert('x')</script>\u{1b}[31m\"&\r\n";
        let e = html(name);
        assert_eq!(e, "&lt;script&gt;alert(&#39;x&#39;)&lt;/script&gt;\\u{1b}[31m&quot;&amp;\\u{d}\\u{a}");
        assert!(!e.chars().any(|c| c.is_control() || "<>\"'".contains(c)));
        assert_eq!(html("nu~ = 0.25 ± 0.01"), "nu~ = 0.25 ± 0.01");
    }

    #[test]
    fn label_values_keep_to_one_line() {
        assert_eq!(label("a\"b\\c\nd\u{1b}e"), "a\\\"b\\\\c\\nde");
    }
}

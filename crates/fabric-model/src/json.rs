//! Reading JSON documents with errors worded for a person: the field path, and serde's
//! message with Rust's type names (`struct FabricParams`, `tuple variant Dist::Uniform`)
//! replaced by what the document should hold.

use crate::error::FieldError;
use serde::de::DeserializeOwned;

/// Parse `text` as a `T`; `kind` names the document ("a parameter file") and `siblings`
/// lists (key, kind) pairs that identify other documents, so that a swapped file is named.
pub fn parse<T: DeserializeOwned>(
    text: &str,
    kind: &str,
    siblings: &[(&str, &str)],
) -> Result<T, FieldError> {
    let de = &mut serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let top_level = path.split(['.', '[']).count() <= 1;
        if top_level {
            if let Ok(serde_json::Value::Object(map)) = serde_json::from_str(text) {
                for (key, other) in siblings {
                    if map.contains_key(*key) {
                        return FieldError::new("", format!("this is {other}, not {kind}"));
                    }
                }
            }
        }
        FieldError::new(path, humanise(&e.inner().to_string()))
    })
}

/// Replace Rust type descriptions in a serde message by JSON words.
pub fn humanise(message: &str) -> String {
    let words: Vec<&str> = message.split(' ').collect();
    let mut out: Vec<String> = Vec::with_capacity(words.len());
    let mut i = 0;
    while i < words.len() {
        let w = words[i];
        let next = words.get(i + 1).copied().unwrap_or("");
        let (replacement, used) = match (w, next) {
            ("struct", _) if !next.is_empty() => ("a JSON object".to_string(), 2),
            ("tuple", "variant") | ("tuple", "struct") => {
                let n = elements(&words, i + 3);
                (format!("a list of {}", n.unwrap_or("several values")), 3)
            }
            ("tuple", _) => ("a list".to_string(), 1),
            ("unit", "variant") | ("newtype", "variant") | ("struct", "variant") => {
                ("a name".to_string(), 3)
            }
            ("enum", _) if !next.is_empty() => ("one of the allowed names".to_string(), 2),
            ("map,", _) => ("a JSON object,".to_string(), 1),
            ("map", _) => ("a JSON object".to_string(), 1),
            ("sequence", _) | ("sequence,", _) => (w.replace("sequence", "a list"), 1),
            _ => (w.to_string(), 1),
        };
        out.push(replacement);
        i += used;
        // "with N elements" after a described struct or tuple: already said, or noise.
        if used > 1 && words.get(i) == Some(&"with") {
            i += 3;
        }
    }
    out.join(" ")
}

/// "with N elements" starting at `i`: the N.
fn elements<'a>(words: &[&'a str], i: usize) -> Option<&'a str> {
    match (words.get(i), words.get(i + 1), words.get(i + 2)) {
        (Some(&"with"), Some(n), Some(e)) if e.starts_with("element") => Some(match *n {
            "2" => "two numbers",
            "3" => "three numbers",
            _ => n,
        }),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rust_types_become_json_words() {
        let m = humanise("invalid type: sequence, expected struct FabricParams with 7 elements");
        assert_eq!(m, "invalid type: a list, expected a JSON object");
        let m = humanise("invalid length 1, expected tuple variant Dist::Uniform with 2 elements");
        assert_eq!(m, "invalid length 1, expected a list of two numbers");
        assert!(!humanise("invalid type: map, expected enum Encoding").contains("enum"));
    }
}

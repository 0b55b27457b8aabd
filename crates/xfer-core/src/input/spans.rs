//! Where each value of a YAML file is: a map from a value's path (`stages.finetune.train.init`,
//! list items by index: `tasks.2`) to its line and column, read from the
//! event stream of a second parser, so that every spec error can point at
//! `file:line:col`.
use std::collections::HashMap;

use saphyr_parser::{Event, Parser};

/// A position in the file: line and column, both 1-based.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct Location {
    pub line: usize,
    pub col: usize,
}

/// A key given twice in one mapping.
#[derive(Clone, Debug, PartialEq)]
pub struct Duplicate {
    /// The mapping's path, `""` at the top.
    pub path: String,
    pub key: String,
    pub first: Location,
    pub again: Location,
}

/// Positions of values (`path`) and of mapping keys (`path` + `#key`),
/// and what serde_yaml reports without a useful position: keys given twice
/// and the starts of documents after the first.
#[derive(Debug, Default)]
pub struct Spans {
    map: HashMap<String, Location>,
    /// Keys repeated within a mapping, in file order.
    pub duplicates: Vec<Duplicate>,
    /// Where each document starts (a second one is an error in xfer's files).
    pub documents: Vec<Location>,
}

enum Frame {
    Map {
        key: Option<String>,
        seen: HashMap<String, Location>,
    },
    Seq {
        index: usize,
    },
}

fn join(stack: &[Frame]) -> String {
    let mut parts = Vec::new();
    for f in stack {
        match f {
            Frame::Map { key: Some(k), .. } => parts.push(k.clone()),
            Frame::Map { key: None, .. } => {}
            Frame::Seq { index } => parts.push(index.to_string()),
        }
    }
    parts.join(".")
}

impl Spans {
    /// Indexes `text`; a syntax error leaves the index partial (serde_yaml
    /// reports the error itself).
    pub fn index(text: &str) -> Spans {
        let mut spans = Spans::default();
        let mut stack: Vec<Frame> = Vec::new();
        for item in Parser::new_from_str(text) {
            let Ok((event, span)) = item else { break };
            let at = Location {
                line: span.start.line(),
                col: span.start.col() + 1,
            };
            // Is this event a mapping key?
            let is_key = matches!(stack.last(), Some(Frame::Map { key: None, .. }));
            match event {
                Event::DocumentStart(_) => spans.documents.push(at),
                Event::Scalar(value, ..) if is_key => {
                    let path = join(&stack);
                    if let Some(Frame::Map { key, seen }) = stack.last_mut() {
                        match seen.get(value.as_ref()) {
                            Some(&first) => spans.duplicates.push(Duplicate {
                                path,
                                key: value.to_string(),
                                first,
                                again: at,
                            }),
                            None => {
                                seen.insert(value.to_string(), at);
                            }
                        }
                        *key = Some(value.to_string());
                    }
                    spans
                        .map
                        .entry(format!("{}#key", join(&stack)))
                        .or_insert(at);
                }
                Event::Scalar(..) | Event::Alias(..) => {
                    spans.map.entry(join(&stack)).or_insert(at);
                    Self::after_value(&mut stack);
                }
                Event::MappingStart(..) | Event::SequenceStart(..) => {
                    spans.map.entry(join(&stack)).or_insert(at);
                    stack.push(if matches!(event, Event::MappingStart(..)) {
                        Frame::Map {
                            key: None,
                            seen: HashMap::new(),
                        }
                    } else {
                        Frame::Seq { index: 0 }
                    });
                }
                Event::MappingEnd | Event::SequenceEnd => {
                    stack.pop();
                    Self::after_value(&mut stack);
                }
                _ => {}
            }
        }
        spans
    }

    fn after_value(stack: &mut [Frame]) {
        match stack.last_mut() {
            Some(Frame::Map { key, .. }) => *key = None,
            Some(Frame::Seq { index }) => *index += 1,
            None => {}
        }
    }

    /// The location of the value at `path`, else of its nearest ancestor.
    pub fn value(&self, path: &str) -> Location {
        let mut p = path.to_owned();
        loop {
            if let Some(l) = self.map.get(&p) {
                return *l;
            }
            match p.rfind('.') {
                Some(i) => p.truncate(i),
                None => {
                    return self
                        .map
                        .get("")
                        .copied()
                        .unwrap_or(Location { line: 1, col: 1 })
                }
            }
        }
    }

    /// The location of the key that names `path`, else of its value.
    pub fn key(&self, path: &str) -> Location {
        self.map
            .get(&format!("{path}#key"))
            .copied()
            .unwrap_or_else(|| self.value(path))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_keys_and_list_items_are_located() {
        let text = "tasks: [right, lefty]\nstages:\n  a:\n    train:\n      iterations: 5\n";
        let s = Spans::index(text);
        assert_eq!(s.value("tasks.1"), Location { line: 1, col: 16 });
        assert_eq!(s.key("stages.a"), Location { line: 3, col: 3 });
        assert_eq!(
            s.value("stages.a.train.iterations"),
            Location { line: 5, col: 19 }
        );
        assert_eq!(
            s.value("stages.a.train.missing"),
            Location { line: 5, col: 7 }
        );
    }

    #[test]
    fn repeated_keys_and_second_documents_are_found() {
        let s = Spans::index("seeds: [0]\nstages:\n  a: {}\n  a: {}\n---\nx: 1\n");
        assert_eq!(
            s.duplicates,
            vec![Duplicate {
                path: "stages".into(),
                key: "a".into(),
                first: Location { line: 3, col: 3 },
                again: Location { line: 4, col: 3 }
            }]
        );
        assert_eq!(s.documents.len(), 2);
        assert_eq!(s.documents[1].line, 5);
    }
}

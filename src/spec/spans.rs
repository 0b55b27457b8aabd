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

/// Positions of values (`path`) and of mapping keys (`path` + `#key`).
#[derive(Debug, Default)]
pub struct Spans {
    map: HashMap<String, Location>,
}

enum Frame {
    Map { key: Option<String> },
    Seq { index: usize },
}

fn join(stack: &[Frame]) -> String {
    let mut parts = Vec::new();
    for f in stack {
        match f {
            Frame::Map { key: Some(k) } => parts.push(k.clone()),
            Frame::Map { key: None } => {}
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
            let at = Location { line: span.start.line(), col: span.start.col() + 1 };
            // Is this event a mapping key?
            let is_key = matches!(stack.last(), Some(Frame::Map { key: None }));
            match event {
                Event::Scalar(value, ..) if is_key => {
                    if let Some(Frame::Map { key }) = stack.last_mut() {
                        *key = Some(value.to_string());
                    }
                    spans.map.insert(format!("{}#key", join(&stack)), at);
                }
                Event::Scalar(..) | Event::Alias(..) => {
                    spans.map.insert(join(&stack), at);
                    Self::after_value(&mut stack);
                }
                Event::MappingStart(..) | Event::SequenceStart(..) => {
                    spans.map.insert(join(&stack), at);
                    stack.push(if matches!(event, Event::MappingStart(..)) {
                        Frame::Map { key: None }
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
            Some(Frame::Map { key }) => *key = None,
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
                None => return self.map.get("").copied().unwrap_or(Location { line: 1, col: 1 }),
            }
        }
    }

    /// The location of the key that names `path`, else of its value.
    pub fn key(&self, path: &str) -> Location {
        self.map.get(&format!("{path}#key")).copied().unwrap_or_else(|| self.value(path))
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
        assert_eq!(s.value("stages.a.train.iterations"), Location { line: 5, col: 19 });
        assert_eq!(s.value("stages.a.train.missing"), Location { line: 5, col: 7 });
    }
}

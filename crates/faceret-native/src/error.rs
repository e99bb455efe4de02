//! The executor's errors, by kind. Every function of the crate returns a [`NativeError`]; at
//! faceret's boundary (`faceret::runtime::native`, which knows the model file) it becomes
//! `faceret::Error`: an operator or a form the executor does not run is
//! `Error::UnsupportedModel` with the operator and the node, a failure of a compiled plan
//! `Error::Runtime`, anything else wrong with the model `Error::Format` of the model file.
//! Their texts are the messages users read, so they are kept word for word.

use crate::operators::OPERATORS;

pub type NativeResult<T> = std::result::Result<T, NativeError>;

/// What went wrong in the native backend. Leaf kinds carry the sentence that says it;
/// [`NativeError::Node`] and [`NativeError::In`] say where.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NativeError {
    /// The bytes are not a readable ONNX model: the protobuf wire format, a tensor's stored
    /// data that does not fit its dimensions.
    #[error("{0}")]
    Malformed(String),
    /// An operator the backend does not run (outside [`operators()`](crate::operators), or
    /// outside the default domain: `com.microsoft:FusedMatMul`).
    #[error(
        "operator {operator} is not supported by the native backend (it runs {})",
        operator_list()
    )]
    UnsupportedOperator { operator: String },
    /// A form the backend does not read or run, of the file (external data, sparse
    /// initializers, an element type) or of a known operator (a `Cast` target, an `Einsum`
    /// ellipsis, integer `Pow`, training-mode batch normalisation).
    #[error("{0}")]
    Unsupported(String),
    /// A node's attribute or inputs as declared: missing, of the wrong kind, a value out of
    /// range, the wrong number of inputs or outputs.
    #[error("{0}")]
    Attribute(String),
    /// Operands whose shapes do not fit the operator: shapes that do not broadcast or
    /// multiply, a reshape that does not fit, an index or axis out of range.
    #[error("{0}")]
    Shape(String),
    /// An operand of the wrong element type, or one that is missing.
    #[error("{0}")]
    Operand(String),
    /// A size limit of the backend: a rank above `MAX_RANK`, a tensor over `MAX_BYTES`, the
    /// memory a plan may hold while compiling.
    #[error("{0}")]
    Limit(String),
    /// The graph as a whole: a bundle input or output it lacks, a name no node computes.
    #[error("{0}")]
    Graph(String),
    /// A broken invariant of the backend itself (a bug, never the model's fault).
    #[error("internal: {0}")]
    Internal(String),
    /// The error happened in this node (`Gather node 'g'`).
    #[error("{node}: {error}")]
    Node {
        node: String,
        error: Box<NativeError>,
    },
    /// The error happened in this part of the model (`tensor 'W'`, `a table tensor`).
    #[error("{place}: {error}")]
    In {
        place: String,
        error: Box<NativeError>,
    },
}

/// The operators the backend runs, for the unsupported-operator message.
fn operator_list() -> String {
    OPERATORS
        .iter()
        .map(|(n, ..)| *n)
        .collect::<Vec<_>>()
        .join(", ")
}

impl NativeError {
    pub fn malformed(m: impl Into<String>) -> Self {
        NativeError::Malformed(m.into())
    }
    pub fn unsupported(m: impl Into<String>) -> Self {
        NativeError::Unsupported(m.into())
    }
    pub fn attribute(m: impl Into<String>) -> Self {
        NativeError::Attribute(m.into())
    }
    pub fn shape(m: impl Into<String>) -> Self {
        NativeError::Shape(m.into())
    }
    pub fn operand(m: impl Into<String>) -> Self {
        NativeError::Operand(m.into())
    }
    pub fn limit(m: impl Into<String>) -> Self {
        NativeError::Limit(m.into())
    }
    pub fn graph(m: impl Into<String>) -> Self {
        NativeError::Graph(m.into())
    }
    pub fn internal(m: impl Into<String>) -> Self {
        NativeError::Internal(m.into())
    }

    /// This error, in node `node` (its label).
    pub fn at_node(self, node: impl Into<String>) -> Self {
        NativeError::Node {
            node: node.into(),
            error: Box::new(self),
        }
    }

    /// This error, in `place` of the model.
    pub fn within(self, place: impl Into<String>) -> Self {
        NativeError::In {
            place: place.into(),
            error: Box::new(self),
        }
    }

    /// The error under every [`NativeError::Node`] and [`NativeError::In`].
    pub fn root(&self) -> &NativeError {
        let mut e = self;
        while let NativeError::Node { error, .. } | NativeError::In { error, .. } = e {
            e = error;
        }
        e
    }

    /// The innermost node it happened in, when one is known.
    pub fn node(&self) -> Option<&str> {
        let mut e = self;
        let mut found = None;
        loop {
            match e {
                NativeError::Node { node, error } => {
                    found = Some(node.as_str());
                    e = error;
                }
                NativeError::In { error, .. } => e = error,
                _ => return found,
            }
        }
    }

    /// Whether it is something the backend does not run (rather than a broken model).
    pub fn is_unsupported(&self) -> bool {
        matches!(
            self.root(),
            NativeError::UnsupportedOperator { .. } | NativeError::Unsupported(_)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn places_wrap_and_unwrap() {
        let e = NativeError::UnsupportedOperator {
            operator: "Tanh".into(),
        }
        .at_node("Tanh node 'squash'");
        assert!(e.to_string().starts_with(
            "Tanh node 'squash': operator Tanh is not supported by the native backend (it runs Abs,"
        ));
        assert_eq!(e.node(), Some("Tanh node 'squash'"));
        assert!(e.is_unsupported());
        let e = NativeError::limit("shape [9] holds more than 4 values")
            .within("tensor 'W'")
            .at_node("Gather node 'g'");
        assert_eq!(
            e.to_string(),
            "Gather node 'g': tensor 'W': shape [9] holds more than 4 values"
        );
        assert!(matches!(e.root(), NativeError::Limit(_)));
        assert!(!e.is_unsupported());
        assert_eq!(NativeError::internal("x").to_string(), "internal: x");
    }
}

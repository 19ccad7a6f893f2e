//! glTF 2.0 / GLB loading. (Filled in by the glTF work.)

"""Cross-cutting service code: settings (pydantic-settings), security, middleware, connection limits,
logging, metrics, and the document formats both front ends parse (``formats``)."""

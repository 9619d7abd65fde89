"""Constants, array types, status codes and small dense linear algebra."""

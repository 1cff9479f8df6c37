"""Place-recognition methods, each behind the `Method` interface of `vinebench.methods.base`."""

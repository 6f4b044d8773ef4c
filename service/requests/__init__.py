"""What the front ends (REST, Foxglove) share: the request bodies and their translation into facade calls."""

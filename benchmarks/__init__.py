"""Speed and accuracy studies (not part of the default tests)."""

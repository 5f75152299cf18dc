"""twolink command-line tool."""

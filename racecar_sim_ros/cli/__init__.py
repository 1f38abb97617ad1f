"""The one ``racecar_sim`` command line: ``main`` builds the parser from one module per subcommand;
``common`` holds the shared options, the progress bar and the error line. Nothing imports this layer."""

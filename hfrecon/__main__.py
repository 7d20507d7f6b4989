from hfrecon.cli import main

if __name__ == "__main__":  # not when imported (a multiprocessing spawn re-imports __main__)
    main()

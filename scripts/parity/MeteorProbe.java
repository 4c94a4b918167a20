// Prints what METEOR 1.5's own classes make of each input line, for vti's golden fixtures:
//   java -cp meteor-1.5.jar:. MeteorProbe norm   (Normalizer, English, punctuation kept, lower-cased)
//   java -cp meteor-1.5.jar:. MeteorProbe stem   (the Snowball English stemmer)
import java.io.*;
import edu.cmu.meteor.util.Normalizer;
import edu.cmu.meteor.util.Constants;
import org.tartarus.snowball.ext.englishStemmer;

public class MeteorProbe {
    public static void main(String[] args) throws Exception {
        BufferedReader in = new BufferedReader(new InputStreamReader(System.in, "UTF-8"));
        PrintStream out = new PrintStream(System.out, true, "UTF-8");
        englishStemmer stemmer = new englishStemmer();
        String line;
        while ((line = in.readLine()) != null) {
            if (args[0].equals("norm")) {
                out.println(Normalizer.normalizeLine(line, Constants.LANG_EN, true).toLowerCase());
            } else {
                stemmer.setCurrent(line);
                stemmer.stem();
                out.println(stemmer.getCurrent());
            }
        }
    }
}

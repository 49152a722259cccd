// Drives one instrument of a Fissure package live and prints the forces (as drive_spatula.c).
//   mono DriveSpatula.exe PACKAGE.fsp [STEPS] [OFFSET_MM]
// Build: mcs -out:DriveSpatula.exe Fissure.cs DriveSpatula.cs (Mono), or add both files to a
// .NET console project. The native library must be on the loader's path (LD_LIBRARY_PATH).
using System;
using System.Globalization;

static class DriveSpatula
{
    static string R(double v) => v.ToString("R", CultureInfo.InvariantCulture);

    static int Main(string[] args)
    {
        if (args.Length < 1) { Console.Error.WriteLine("usage: DriveSpatula PACKAGE.fsp [STEPS] [OFFSET_MM]"); return 2; }
        int steps = args.Length > 1 ? int.Parse(args[1], CultureInfo.InvariantCulture) : 100;
        double offset = args.Length > 2 ? double.Parse(args[2], CultureInfo.InvariantCulture) * 1e-3 : 0.0;
        using (var scene = new Fissure.Scene(args[0]))
        using (var haptics = scene.StartHaptics(0, new Fissure.DeviceLimits { MaxForce = 3.3, MaxStiffness = 1000.0, MaxTorque = 0.0, MaxRotationalStiffness = 0.049 }))
        {
            int removed = 0;
            var names = new string[scene.Info.NumInstruments];
            for (ulong i = 0; i < scene.Info.NumInstruments; i++) names[i] = scene.InstrumentName(i);
            Console.WriteLine("step,time_s,instrument,fx_n,fy_n,fz_n,contact_nodes,removed_total");
            for (int k = 0; k < steps; k++)
            {
                var pose = scene.ScriptedPose(0, scene.Info.Time + scene.Info.Dt);
                if (offset != 0.0)
                {
                    var q = pose.Orientation;
                    // The blade's thickness axis: local z rotated by q.
                    double ax = 2 * (q.X * q.Z + q.W * q.Y), ay = 2 * (q.Y * q.Z - q.W * q.X), az = 1 - 2 * (q.X * q.X + q.Y * q.Y);
                    pose.Position.X += offset * ax; pose.Position.Y += offset * ay; pose.Position.Z += offset * az;
                }
                scene.SetInstrumentPose(0, pose);
                var r = scene.Step();
                removed += scene.RemovedElements().Length;
                for (ulong i = 0; i < scene.Info.NumInstruments; i++)
                {
                    var w = scene.InstrumentWrench(i);
                    Console.WriteLine(r.Step + "," + R(r.Time) + "," + names[i] + "," + R(w.Force.X) + "," + R(w.Force.Y) + "," +
                                      R(w.Force.Z) + "," + r.ContactNodes + "," + r.RemovedTotal);
                }
            }
            // The haptic force a device resting at the blade's pose would feel 5 ms after the last step.
            var felt = haptics.Sample(scene.Info.Time + 0.005, scene.InstrumentPose(0));
            Console.Error.WriteLine("removed " + removed + " elements; haptic force " + R(felt.Force.X) + " " + R(felt.Force.Y) + " " + R(felt.Force.Z) + " N");
            var b = scene.Boundary();
            Console.Error.WriteLine("boundary: " + b.regions.Length + " triangles (version " + b.version + ")");
        }
        return 0;
    }
}
